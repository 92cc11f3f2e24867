"""Checks that the rig hardware is what it claims, and a command path that cannot jump.

The envelope (:mod:`.envelope`) judges each sample against fixed limits. These judge
the hardware against what the bridge asked of it:

- :class:`CommandShaper`: every command passes velocity and acceleration slew limits
  (a margin inside the envelope), per nominal period, so neither a computation
  nor a stall of the computer can make the command jump;
- :class:`FollowMonitor`: the measured segment against the actuator model's response
  to the commands sent (the identified delay and dynamics), so an actuator that stops
  following trips ``not_following``;
- :class:`ApproachCheck`: on the approach the load cell must show a contact force that
  rises with the expected sign while the segment descends; a negative or implausible
  force refuses to close the loop (``load_cell_implausible``);
- :class:`ParkCheck`: a park counts only when the measured state confirms it in time;
- :class:`RigClock`: the rig's clock against the caller's, from the freshest samples,
  so the samples of a backlog are known for old when they are taken;
- :func:`offset_drift`: the load cell read again at park against its tare.

Pure code (no ROS, no clock of its own): the caller passes sample stamps and its
monotonic time.
"""

from __future__ import annotations

from collections import deque
import math

from panto_ros.physics.rig.actuator import Actuator
from panto_ros.physics.rig.config import RigConfig

#: The shaped command's velocity and acceleration stay this fraction of the envelope's:
#: the actuator's second-order response overshoots a ramp's velocity by its step
#: overshoot (9.5 % at zeta 0.6), which must stay inside the limit.
SHAPE_MARGIN = 0.8


class CommandShaper:
    """Velocity and acceleration slew limits on the command, per nominal period ``dt``.

    Each command moves at most ``v dt`` from the previous one and changes its rate by at
    most ``a dt``, however long it has been since the previous one: after a stall the
    hardware, which held the last command, gets a command one period further, not the
    whole way at once. Given the caller's clock (``now``), the travel is also budgeted on
    it: the budget grows at ``v`` per second up to one period's ``v dt``, so a burst of
    commands sent within a millisecond (a backlog taken after a stall, of which the
    hardware applies only the newest) moves no further than one command would.
    ``limited`` counts the commands that were shaped.
    """

    def __init__(self, velocity: float, acceleration: float, dt: float):
        self.v_max = SHAPE_MARGIN * float(velocity)
        self.a_max = SHAPE_MARGIN * float(acceleration)
        self.dt = float(dt)
        self.reset(0.0)

    def reset(self, u: float) -> None:
        """Start at rest at ``u``."""
        self.u = float(u)
        self.rate = 0.0
        self.limited = 0
        self.budget = self.v_max * self.dt
        self._t = None
        self._target = None

    def __call__(self, target: float, now: float | None = None) -> float:
        """Return the shaped command toward ``target`` (``now``: the caller's clock, s)."""
        dt = self.dt
        d = float(target) - self.u
        # Brake in time: no faster than steps slowing by a dt each can stop within the
        # remaining distance (v^2 / 2a + v dt / 2 = d), so a step target is not overshot.
        # Judged relative to the target's own motion, so a moving target that the command
        # follows is not braked.
        a = self.a_max
        w = 0.0 if self._target is None else (float(target) - self._target) / dt
        self._target = float(target)
        brake = math.sqrt(0.25 * (a * dt) ** 2 + 2.0 * a * abs(d)) - 0.5 * a * dt
        rel = max(brake, min(abs(d) / dt, a * dt))
        want = w + max(-rel, min(rel, d / dt - w))
        want = max(-self.v_max, min(self.v_max, want))
        step = self.a_max * dt
        rate = max(self.rate - step, min(self.rate + step, want))
        if now is not None:
            if self._t is not None:
                self.budget = min(self.v_max * dt,
                                  self.budget + self.v_max * max(0.0, now - self._t))
            self._t = float(now)
            if abs(rate) * dt > self.budget:
                rate = math.copysign(self.budget / dt, rate)
            self.budget -= abs(rate) * dt
        if abs(rate * dt - d) > 1e-12:
            self.limited += 1
        self.rate = rate
        self.u += rate * dt
        return self.u


class FollowMonitor:
    """The measured segment against the actuator model driven by the commands sent.

    The model (:class:`.actuator.Actuator`, the rig config's delay, dynamics and
    saturations) runs open loop from the commands; a slow pull toward the measurement
    (time constant ``TAU``) keeps a small model error from accumulating, while an
    actuator that stops following opens an error that grows with the command's motion.
    An error beyond ``tolerance`` for ``time`` trips.
    """

    TAU = 1.0  # s, the pull of the model toward the measurement

    def __init__(self, rig: RigConfig, dt: float, substeps: int = 2):
        self.model = Actuator(rig.actuator, float(dt) / substeps, period=float(dt))
        self.h = float(dt) / substeps
        self.tolerance = rig.limits.follow_error
        self.time = rig.limits.follow_time
        self.started = False
        self.error = 0.0
        self.max_error = 0.0
        self._over_since = None
        self._checked = None

    def start(self, t: float, z: float, v: float = 0.0) -> None:
        """Start the model at the measured state at sample time ``t``."""
        self.model.reset(float(z), float(t))
        self.model.v = float(v)
        self.started = True
        self.error = 0.0
        self._over_since = None
        self._checked = None

    def command(self, t: float, u: float, velocity: float | None = None) -> None:
        """Record the command ``u`` (and its ``velocity``), in effect from sample time ``t``."""
        if self.started:
            self.model.command(t, u, velocity)

    def check(self, t: float, z: float) -> tuple[float, float] | None:
        """Advance the model to ``t``; return (error, duration) once it trips, else None."""
        if not self.started:
            return None
        m = self.model
        if t - m.t > 1.0:  # a long gap (a stall): restart rather than integrate it
            self.start(t, z)
            return None
        while m.t + 0.5 * self.h <= t:
            m.substep()
        self.error = err = z - m.z
        self.max_error = max(self.max_error, abs(err))
        m.z += err * min(1.0, (t - self._checked) / self.TAU) if self._checked is not None else 0.0
        self._checked = t
        if abs(err) > self.tolerance:
            if self._over_since is None:
                self._over_since = t
            if t - self._over_since >= self.time:
                return err, t - self._over_since
        else:
            self._over_since = None
        return None


class ApproachCheck:
    """Load-cell plausibility on the approach, before the loop closes.

    While the segment descends onto the pantograph the contact force must rise with the
    positive sign (pressing the wire). A force below ``-negative`` for ``NEGATIVE_SAMPLES``
    samples in a row is a reversed or miswired cell; at the end of the settle time the
    force must lie between ``contact_min`` and ``force_max``, must have started near 0 N
    (the tare) and risen through 20 % and 80 % of itself only after the segment had
    descended. ``stiffness`` is the apparent contact stiffness of that rise (N/m: 60 %
    of the settled force over the descent between the two), reported.
    """

    NEGATIVE_SAMPLES = 10

    def __init__(self, rig: RigConfig):
        # The tare leaves only noise and inertia out of contact: well inside the settle
        # band plus four noise rms.
        self.negative = rig.settle_band + 4.0 * rig.load_cell.noise_rms
        self.contact_min = rig.limits.contact_min
        self.force_max = rig.limits.force_max
        self.reset()

    def reset(self) -> None:
        """Forget the approach (a new activation)."""
        self.z0 = None
        self.points: list[tuple[float, float]] = []
        self._negative = 0
        self.min_force = math.inf
        self.stiffness = None        # N/m, apparent contact stiffness of the rise
        self.contact_descent = None  # m, descent from the approach's start to contact

    def sample(self, z: float, force: float, record: bool = True) -> str | None:
        """Take one sample of the approach; return the reason to refuse, or None.

        ``record``: the sample is part of the first descent (the rise is judged on it).
        """
        if self.z0 is None:
            self.z0 = float(z)
        self.min_force = min(self.min_force, force)
        if record and len(self.points) < 100000:
            self.points.append((self.z0 - float(z), float(force)))
        if force < -self.negative:
            self._negative += 1
            if self._negative >= self.NEGATIVE_SAMPLES:
                return (f'the load cell reads {force:.1f} N on the approach (below '
                        f'-{self.negative:.1f} N for {self._negative} samples): the '
                        'contact force must rise positive as the segment presses the '
                        'pantograph; is the load cell sign or wiring reversed?')
        else:
            self._negative = 0
        return None

    def judge(self, t0_force: float) -> str | None:
        """Judge the settled force at the end of the approach; return a reason, or None."""
        if not math.isfinite(t0_force) or t0_force <= self.contact_min:
            return (f'the settled contact force is {t0_force:.1f} N (must be above '
                    f'{self.contact_min:g} N): no contact, or a load cell that does not '
                    'see it; the loop stays open')
        if t0_force >= self.force_max:
            return (f'the settled contact force is {t0_force:.1f} N, at or above the '
                    f'{self.force_max:g} N limit; the loop stays open')
        pts = self.points
        if pts and abs(pts[0][1]) > self.negative:
            return (f'the load cell read {pts[0][1]:.1f} N at park, before the approach '
                    '(the tare should leave about 0 N): the tare does not hold, or the '
                    'segment was not clear of the pantograph')
        d20 = next((d for d, f in pts if f >= 0.2 * t0_force), None)
        d80 = next((d for d, f in pts if f >= 0.8 * t0_force), None)
        if d20 is None or d80 is None or d20 <= 0.0:
            return (f'the force did not rise as the segment descended onto the pantograph '
                    f'(settled at {t0_force:.1f} N); is the load cell reading this segment?')
        # The rise from 20 % to 80 % of the settled force over the descent it took; a
        # rise within one sample leaves only a lower bound (one sample's travel).
        step = max(d80 - d20, max((abs(pts[i + 1][0] - pts[i][0])
                                   for i in range(min(len(pts) - 1, 50))), default=0.0))
        self.stiffness = 0.6 * t0_force / step if step > 0 else None
        self.contact_descent = d20
        return None


class ParkCheck:
    """Whether the measured state confirms the park, within ``park_timeout``."""

    def __init__(self, rig: RigConfig):
        self.park = rig.park
        self.tolerance = rig.limits.park_tolerance
        self.timeout = rig.limits.park_timeout
        self.reset()

    def reset(self) -> None:
        """No park asked."""
        self.asked_at = None   # bridge clock when the move to park ended
        self.confirmed = None  # measured (z, v) at park, once confirmed
        self.failed = False
        self.last_z = None

    def asked(self, now: float) -> None:
        """Note that the command reached park at bridge time ``now``."""
        if self.asked_at is None:
            self.asked_at = float(now)

    def observe(self, z: float, v: float, now: float, sampled_at: float) -> None:
        """Take a measured state, which the rig sampled at bridge time ``sampled_at``."""
        self.last_z = float(z)
        if self.asked_at is None or self.confirmed is not None or self.failed:
            return
        if sampled_at >= self.asked_at and abs(z - self.park) <= self.tolerance \
                and abs(v) <= self.tolerance / 0.1:
            self.confirmed = (float(z), float(v))

    def overdue(self, now: float) -> bool:
        """Whether the confirmation is overdue (it then stays failed)."""
        if self.asked_at is None or self.confirmed is not None:
            return False
        if now - self.asked_at > self.timeout:
            self.failed = True
        return self.failed


class RigClock:
    """The rig's time against the caller's clock: the freshest samples' offset.

    A sample stamped ``stamp`` on the rig's clock and taken at ``taken`` on the caller's
    gives ``stamp - taken``, the offset less its transport and wait. The freshest
    sample has the largest, so the offset is the largest over the last ``window``
    seconds (the minimum-delay filter of clock synchronisation). A backlog taken after
    the caller stalled cannot lower it, however regular its samples look among
    themselves (each a period after the last in stamps, taken together): judged
    sample to sample, 170 such samples set the offset to their own lag and looked
    fresh, and the approach they commanded caught up a 170 ms stall, pressing the
    pantograph at 5 times the approach's speed (326 N). A rig whose clock jumps back
    (its time paused) is followed within ``window``.
    """

    def __init__(self, window: float = 1.0):
        self.window = float(window)
        self._best: deque = deque()  # (taken, offset), offsets decreasing

    def sample(self, stamp: float, taken: float) -> None:
        """Take a sample stamped ``stamp`` (rig s) and taken at ``taken`` (caller s)."""
        offset = float(stamp) - float(taken)
        while self._best and self._best[-1][1] <= offset:
            self._best.pop()
        self._best.append((float(taken), offset))
        while self._best[0][0] < taken - self.window:
            self._best.popleft()

    @property
    def offset(self) -> float | None:
        """Return rig time minus the caller's clock (s), or None before any sample."""
        return self._best[0][1] if self._best else None

    def now(self, taken: float) -> float | None:
        """Return the rig's time at the caller's ``taken`` (s), or None."""
        return None if not self._best else float(taken) + self._best[0][1]


def offset_drift(readings, tare: float) -> float:
    """Return the mean of ``readings`` taken at park minus the tare (N)."""
    values = [float(r) for r in readings]
    return sum(values) / len(values) - float(tare)
