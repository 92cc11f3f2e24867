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
- the contact lost and regained ``chatter_count`` times within ``chatter_window``
  (``contact_chatter``; closed loop only). A healthy line at speed loses contact
  rarely and briefly; losses and landings one after another at some 20-30 Hz are a
  limit cycle of the closed HIL loop (its delays against the contact stiffness; see
  Facchinetti & Bruni 2012 on the stability of pantograph HIL loops), each landing
  harder than the last. Measured on virtual_rig after a 74 ms stall of the computer:
  landings of 208, 240, 290 ... 479 N within 0.6 s while every single peak was too
  short for ``force_time``. The trip comes at the third loss, before the peaks grow.
  The force checked is the bridge's measured one: a bridge blind to the segment (its
  state dropped) feeds the line the load cell's uncompensated segment inertia, and the
  loop oscillates with apparent losses while the true force stays up; that trips too.
  A loss ends (and a landing counts) once the force is back above ten times
  ``contact_min`` (10 N at least), so the load cell's noise about zero during one loss counts once;
- a load-cell or actuator-state sample older than ``stale_s`` (``stale``; the caller
  passes the ages, measured on its own clock at the moment it uses the samples).

A trip latches. :class:`Move` is the rate-limited motion used by the ramps (park ->
contact on activate, back on deactivate) and by a trip (hold, then to park at the
park velocity, below the velocity limit by construction of the config).
"""

from __future__ import annotations

import collections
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
    context: dict | None = None  # the bridge's state when it tripped (phase, command, ...)

    def as_dict(self) -> dict:
        """JSON-ready form."""
        out = {'code': self.code, 'reason': self.reason, 't': self.t,
               'value': self.value, 'limit': self.limit}
        if self.context is not None:
            out['context'] = dict(self.context)
        return out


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
        self._in_loss = False
        self._losses = collections.deque()  # start times of the recent contact losses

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
        return self._chatter(t, force) if contact_checks else None

    def _chatter(self, t: float, force: float) -> Trip | None:
        lim = self._limits
        if not self._in_loss and force < lim.contact_min:
            self._in_loss = True
            self._losses.append(t)
            while self._losses and t - self._losses[0] > lim.chatter_window:
                self._losses.popleft()
            if len(self._losses) >= lim.chatter_count:
                span = t - self._losses[0]
                hz = (len(self._losses) - 1) / span if span > 0 else math.inf
                return Trip('contact_chatter', f'contact lost {len(self._losses)} times '
                            f'within {span * 1e3:.0f} ms (measured force below '
                            f'{lim.contact_min:g} N, about {hz:.0f} Hz; limit '
                            f'{lim.chatter_count} within {lim.chatter_window * 1e3:.0f} ms): '
                            'the loop oscillates', t,
                            float(len(self._losses)), float(lim.chatter_count))
        elif self._in_loss and force > 10.0 * max(lim.contact_min, 1.0):
            self._in_loss = False
        return None


class Move:
    """From ``start`` to ``target`` at ``velocity`` after ``hold`` s, one sample at a time.

    The position follows a ramp whose speed is eased in and out over ``ease`` s (a
    cosine blend), so the commanded acceleration stays bounded (velocity / ease).
    """

    #: periods a clocked move advances at most per call (it rides jitter, pauses on stalls)
    CATCH_UP = 5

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
        self._last = None        # caller's clock at the newest call of :meth:`at`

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
        period in, as :meth:`next` is. Each call advances it by the time since the last
        one, at most ``CATCH_UP`` periods: a stall of the caller pauses the move rather
        than jump it on by the stall (an approach that caught up a 130 ms stall pressed
        the pantograph at contact at up to the shaper's speed, 15 times the approach's).
        """
        now = float(now)
        if self.started_at is None:
            self.started_at = self._last = now - self.dt
        self.elapsed += min(max(0.0, now - self._last), self.CATCH_UP * self.dt)
        self._last = max(self._last, now)
        self.k += 1
        return self.start + (self.target - self.start) * self._fraction(self.elapsed
                                                                        - self.hold)

    @property
    def done(self) -> bool:
        """Whether the target has been reached."""
        return self.elapsed - self.hold >= self.travel
