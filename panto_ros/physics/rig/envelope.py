"""The rig's safety envelope and the moves to and from the pantograph, as pure code.

The envelope (:class:`Envelope`) is built once from the rig config's ``limits`` and
has no setter: the node that owns it exposes the limits as read-only parameters, so
no parameter call can widen them. Every hardware sample goes through
:meth:`Envelope.check`, which returns the first violated limit as a :class:`Trip`:

- a non-finite value in any input (``nan_input``);
- the segment outside the stroke (``stroke``), faster than the velocity limit
  (``velocity``: the reported velocity, or the position change between two samples)
  or accelerating beyond the acceleration limit (``acceleration``: measured, or the
  change of the reported velocity between two samples);
- the contact force above ``force_max`` for longer than ``force_time`` (``force``);
- the contact force below ``contact_min`` for longer than ``contact_loss_time``
  (``contact_loss``; only checked while the loop is closed);
- a load-cell or actuator-state sample older than ``stale_s`` (``stale``; the caller
  passes the ages, measured on its own clock at the moment it uses the samples).

A trip latches. :class:`Move` is the rate-limited motion used by the ramps (park ->
contact on activate, back on deactivate) and by a trip (hold, then to park at the
park velocity, below the velocity limit by construction of the config).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from panto_ros.physics.rig.config import Limits


@dataclass(frozen=True)
class Trip:
    """Why the envelope tripped."""

    code: str        # nan_input | stroke | velocity | acceleration | force | contact_loss
    #                  | stale | estop | ...
    reason: str      # one sentence for the console, /diagnostics, the bag and the report
    t: float         # s, sample time of the trip
    value: float = float('nan')
    limit: float = float('nan')

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {'code': self.code, 'reason': self.reason, 't': self.t,
                'value': self.value, 'limit': self.limit}


class Envelope:
    """Checks every hardware sample against fixed limits; the first violation trips."""

    def __init__(self, limits: Limits):
        self._limits = limits
        self.reset()

    @property
    def limits(self) -> Limits:
        """The limits (a frozen dataclass: read-only)."""
        return self._limits

    def reset(self) -> None:
        """Clear the timers (not a latched trip: that is the owner's business)."""
        self._over_since = None
        self._loss_since = None

    def check(self, t: float, *, z: float, v: float, a: float, force: float,
              ages: dict | None = None, contact_checks: bool = True,
              extra: dict | None = None, dz_dt: float | None = None) -> Trip | None:
        """Return the first violated limit for this sample, or None."""
        lim = self._limits
        inputs = {'segment position': z, 'segment velocity': v, 'segment acceleration': a,
                  'contact force': force, **(extra or {})}
        for name, value in inputs.items():
            if not math.isfinite(value):
                return Trip('nan_input', f'non-finite {name} ({value!r})', t, value)
        for name, age in (ages or {}).items():
            if age > lim.stale_s:
                return Trip('stale', f'{name} sample is {age * 1e3:.1f} ms old (limit '
                            f'{lim.stale_s * 1e3:.1f} ms)', t, age, lim.stale_s)
        lo, hi = lim.stroke
        if z < lo or z > hi:
            return Trip('stroke', f'segment at {z * 1e3:.1f} mm, outside the stroke '
                        f'[{lo * 1e3:.1f}, {hi * 1e3:.1f}] mm', t, z, hi if z > hi else lo)
        if abs(v) > lim.velocity:
            return Trip('velocity', f'segment velocity {v:.3f} m/s beyond +/-{lim.velocity:g} '
                        'm/s', t, v, lim.velocity)
        if dz_dt is not None and abs(dz_dt) > lim.velocity:
            return Trip('velocity', f'segment moved at {dz_dt:.3f} m/s between two samples, '
                        f'beyond +/-{lim.velocity:g} m/s', t, dz_dt, lim.velocity)
        if abs(a) > lim.acceleration:
            return Trip('acceleration', f'segment acceleration {a:.1f} m/s^2 beyond '
                        f'+/-{lim.acceleration:g} m/s^2', t, a, lim.acceleration)
        if force > lim.force_max:
            if self._over_since is None:
                self._over_since = t
            if t - self._over_since >= lim.force_time:
                return Trip('force', f'contact force {force:.1f} N above {lim.force_max:g} N '
                            f'for {(t - self._over_since) * 1e3:.0f} ms (limit '
                            f'{lim.force_time * 1e3:.0f} ms)', t, force, lim.force_max)
        else:
            self._over_since = None
        if contact_checks and force < lim.contact_min:
            if self._loss_since is None:
                self._loss_since = t
            if t - self._loss_since >= lim.contact_loss_time:
                return Trip('contact_loss', f'contact force {force:.1f} N below '
                            f'{lim.contact_min:g} N for {(t - self._loss_since) * 1e3:.0f} ms '
                            f'(limit {lim.contact_loss_time * 1e3:.0f} ms)', t, force,
                            lim.contact_min)
        else:
            self._loss_since = None
        return None


class Move:
    """From ``start`` to ``target`` at ``velocity`` after ``hold`` s, one sample at a time.

    The position follows a ramp whose speed is eased in and out over ``ease`` s (a
    cosine blend), so the commanded acceleration stays bounded (velocity / ease).
    """

    def __init__(self, start: float, target: float, velocity: float, dt: float,
                 hold: float = 0.0, ease: float = 0.05):
        if not velocity > 0:
            raise ValueError(f'move velocity must be > 0, got {velocity!r}')
        self.start = float(start)
        self.target = float(target)
        self.velocity = float(velocity)
        self.dt = float(dt)
        self.hold = float(hold)
        self.ease = float(ease)
        self.distance = abs(self.target - self.start)
        if self.distance > 0:
            self.ease = min(self.ease, self.distance / self.velocity)
        self.travel = self.distance / self.velocity + self.ease
        self.k = 0
        self.elapsed = 0.0       # s since the move began (hold included)
        self.started_at = None   # caller's clock at the start, for :meth:`at`

    def _fraction(self, s: float) -> float:
        # Travel time T = D / v + ease; speed rises over ease, holds v, falls over ease.
        T, e = self.travel, self.ease
        if self.distance == 0.0 or s >= T:
            return 1.0
        if s <= 0.0:
            return 0.0
        vmax = self.velocity / self.distance  # fraction per second at full speed

        def ramp(x):  # integral of the cosine ease over [0, x], x <= e
            return 0.5 * (x - e / math.pi * math.sin(math.pi * x / e))
        if s < e:
            return vmax * ramp(s)
        if s > T - e:
            return 1.0 - vmax * ramp(T - s)
        return vmax * (ramp(e) + (s - e))

    def next(self) -> float:
        """Return the position for the next sample (one period ``dt`` on)."""
        self.k += 1
        self.elapsed = self.k * self.dt
        return self.start + (self.target - self.start) * self._fraction(self.elapsed
                                                                        - self.hold)

    def at(self, now: float) -> float:
        """Return the position at the caller's time ``now`` (s, monotonic).

        The move runs on that clock, whatever the samples do: the first call is one
        period in, as :meth:`next` is; a stall of the caller moves the position on by
        the stall (the command shaper then limits the step the hardware sees).
        """
        if self.started_at is None:
            self.started_at = float(now) - self.dt
        self.elapsed = max(self.elapsed, float(now) - self.started_at)
        self.k += 1
        return self.start + (self.target - self.start) * self._fraction(self.elapsed
                                                                        - self.hold)

    @property
    def done(self) -> bool:
        """Whether the target has been reached."""
        return self.elapsed - self.hold >= self.travel
