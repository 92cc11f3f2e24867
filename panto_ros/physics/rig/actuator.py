"""The wire-segment actuator and the load cell of a rig, as the virtual rig models them.

Actuator: a position-controlled hydraulic or electric actuator seen from its command,
the way HIL pantograph rigs characterise theirs (Facchinetti et al., VSD 51(4), 2013:
a pure delay plus a second-order closed-loop response): the reference r follows the
commands, delayed by ``delay``, and

    z'' = w_n^2 (r(t - delay) - z) - 2 zeta w_n z'

A position command alone is held until the next (zero-order hold, as a forward
command controller holds it). A position with a velocity (a position-velocity command
interface, a trajectory point as ros2_control's JointTrajectoryController takes it) is
the reference's position and velocity one ``period`` on: the hardware interpolates a
cubic from its present reference to that point at its own rate, then holds (see
:meth:`Actuator.command`). The point is reached a period after the command, half a
period later than a held command's mean: the bridge's horizon counts it.

with the velocity saturated at ``velocity_limit`` and the position stopped at the
``stroke`` ends. Each sub-step uses the exact update of that linear system for the
input held over the sub-step (the delayed command is read at the sub-step's middle,
so the delay is resolved to the sub-step), then applies the saturations.

Load cell: the force the segment puts on it passes a first-order low-pass (the
bridge amplifier's filter, ``cutoff_hz``), plus a constant offset; each sample read
carries white noise of ``noise_rms``.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.rig.config import ActuatorModel, LoadCellModel


def second_order_update(omega: float, zeta: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact update of [z, z'] over ``h`` for z'' = w^2 (u - z) - 2 zeta w z' (u held)."""
    from scipy.linalg import expm
    A = np.array([[0.0, 1.0, 0.0], [-omega ** 2, -2.0 * zeta * omega, omega ** 2],
                  [0.0, 0.0, 0.0]])
    E = expm(A * h)
    return E[:2, :2].copy(), E[:2, 2].copy()


def ramp_update(omega: float, zeta: float, h: float) -> np.ndarray:
    """Input gains of the exact update over ``h`` for u linear from u0 to u1 (2x2).

    [z, z'] at the end = phi [z, z'] + G [u0, u1] (phi: :func:`second_order_update`).
    """
    from scipy.linalg import expm
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, :3] = -omega ** 2, -2.0 * zeta * omega, omega ** 2
    A[2, 3] = 1.0
    E = expm(A * h)
    # u' = (u1 - u0) / h
    return np.column_stack([E[:2, 2] - E[:2, 3] / h, E[:2, 3] / h])


class Actuator:
    """Delay, second-order dynamics, velocity and stroke saturation, stepped by ``h``."""

    def __init__(self, model: ActuatorModel, h: float, period: float | None = None):
        if not h > 0:
            raise ValueError(f'sub-step must be > 0, got {h!r}')
        if period is not None and not period > 0:
            raise ValueError(f'command period must be > 0, got {period!r}')
        self.model = model
        self.h = float(h)
        #: s, the period over which a position-velocity command is interpolated
        self.period = None if period is None else float(period)
        self._phi, self._gam = second_order_update(model.omega, model.damping, self.h)
        # The 2x2 update as plain floats: a sub-step runs tens of times per sample in the
        # bridge's predictors, where numpy's per-call cost outweighs the arithmetic.
        (self._p00, self._p01), (self._p10, self._p11) = self._phi.tolist()
        self._g0, self._g1 = self._gam.tolist()
        (self._r00, self._r01), (self._r10, self._r11) = \
            ramp_update(model.omega, model.damping, self.h).tolist()
        self.reset(0.0)

    def reset(self, z0: float, t0: float = 0.0) -> None:
        """Rest at ``z0``; the command history before ``t0`` is ``z0``."""
        self.t = float(t0)
        self.z = float(z0)
        self.v = 0.0
        self.a = 0.0
        self.u_applied = float(z0)
        self._times: list[float] = [float(t0) - 1.0]
        self._values: list[float] = [float(z0)]
        self.saturated = 0  # sub-steps on a velocity or stroke limit

    def command(self, t: float, u: float, v: float | None = None) -> None:
        """Give the command ``u`` (m), with velocity ``v`` (m/s) or not, from time ``t`` on.

        Without ``v`` the reference steps to ``u`` at ``t`` (before the delay). With it,
        (u, v) is a trajectory point: the reference runs a cubic (Hermite) from its
        position and rate at ``t`` to ``u`` with rate ``v`` at ``t + period``, and holds
        there (the same point again is held). A stream of them, one a period, gives a
        reference with a continuous position and rate, so the segment's acceleration
        is the trajectory's, not a train of kicks (a step of ``v dt`` each period: at
        400 Hz and 0.2 m/s, 300 m/s^2 over the first 0.25 ms, 1 kN on a 3 kg segment).
        """
        t = float(t)
        if v is None:
            self._times.append(t)
            self._values.append(float(u))
            return
        if self.period is None:
            raise ValueError('a position-velocity command needs the command period '
                             '(Actuator(..., period=dt))')
        times = self._times
        u, v = float(u), float(v)
        last = self._values[-1]
        if last.__class__ is not float and last[2] == u and last[3] == v:
            # The same point again (a driver that read no new command): it is held, not
            # started over from the reference's rate.
            return
        i = len(times) - 1
        while i > 0 and times[i] > t:
            i -= 1
        p0, m0 = self._piece(i, t)
        self._times.append(t)
        self._values.append((p0, m0, u, v, self.period))

    def _piece(self, i: int, s: float) -> tuple[float, float]:
        """Return the reference and its rate at ``s`` on command ``i``'s piece."""
        val = self._values[i]
        if val.__class__ is float:
            return val, 0.0
        p0, m0, p1, m1, T = val
        x = (s - self._times[i]) / T
        if x >= 1.0:
            # Held from the piece's end on; at the end itself (the next command's
            # start, in time) the rate is still the piece's.
            return p1, (m1 if x <= 1.0 + 1e-6 else 0.0)
        if x <= 0.0:
            return p0, m0
        # Cubic Hermite from (p0, m0) to (p1, m1) over T.
        x2 = x * x
        x3 = x2 * x
        r = ((2.0 * x3 - 3.0 * x2 + 1.0) * p0 + (x3 - 2.0 * x2 + x) * T * m0
             + (3.0 * x2 - 2.0 * x3) * p1 + (x3 - x2) * T * m1)
        dr = ((6.0 * x2 - 6.0 * x) * (p0 - p1) / T + (3.0 * x2 - 4.0 * x + 1.0) * m0
              + (3.0 * x2 - 2.0 * x) * m1)
        return r, dr

    def _reference(self, s: float) -> float:
        """Return the reference at time ``s`` (before the delay)."""
        times, values = self._times, self._values
        i = len(times) - 1
        while i > 0 and times[i] > s:
            i -= 1
        if i > 0:
            # Commands older than the newest one at or before s are never needed again.
            del times[:i]
            del values[:i]
        val = values[0]
        if val.__class__ is float:
            return val
        return self._piece(0, s)[0]

    _delayed = _reference  # (the name the bridge's predictors call)

    def _at(self, s: float) -> float:
        """Return the reference at ``s``, forgetting no command (``s`` within the kept ones)."""
        times = self._times
        i = len(times) - 1
        while i > 0 and times[i] > s:
            i -= 1
        return self._piece(i, s)[0]

    def substep(self) -> None:
        """Advance by one sub-step ``h``."""
        m = self.model
        mid = self.t + 0.5 * self.h - m.delay
        u = self._delayed(mid)
        z0, v0 = self.z, self.v
        values = self._values
        if values[0].__class__ is float and (len(values) == 1 or values[1].__class__ is float):
            # Held commands: the one in effect at the sub-step's middle, held over it.
            z = self._p00 * z0 + self._p01 * v0 + self._g0 * u
            v = self._p10 * z0 + self._p11 * v0 + self._g1 * u
        else:
            # Interpolated commands: the reference is continuous, taken linear over
            # the sub-step (held at its middle, the acceleration would carry a spurious
            # w_n^2 h v / 2: 80 m/s^2 at 400 Hz, 0.1 m/s and 0.25 ms).
            u0 = self._at(mid - 0.5 * self.h)
            u = self._at(mid + 0.5 * self.h)
            z = self._p00 * z0 + self._p01 * v0 + self._r00 * u0 + self._r01 * u
            v = self._p10 * z0 + self._p11 * v0 + self._r10 * u0 + self._r11 * u
        self.u_applied = u
        vmax = m.velocity_limit
        limited = False
        if abs(v) > vmax or abs(z - z0) > vmax * self.h:
            v = math.copysign(min(abs(v), vmax), v)
            dz = z - z0
            if abs(dz) > vmax * self.h:
                z = z0 + math.copysign(vmax * self.h, dz)
            limited = True
        lo, hi = m.stroke
        if z < lo or z > hi:
            z = min(max(z, lo), hi)
            v = 0.0
            limited = True
        w = m.omega
        a = w * w * (u - z) - 2.0 * m.damping * w * v
        if limited:
            a = (v - v0) / self.h
            self.saturated += 1
        self.z, self.v, self.a = z, v, a
        self.t += self.h


class LoadCell:
    """Offset, first-order low-pass at the sub-step rate, white noise on each sample."""

    def __init__(self, model: LoadCellModel, h: float, seed: int = 0):
        self.model = model
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * model.cutoff_hz * h)
        self.rng = np.random.default_rng(seed)
        self.y = 0.0

    def reset(self, force: float) -> None:
        """Settled on a constant ``force``."""
        self.y = float(force)

    def filter(self, force: float) -> None:
        """Pass one sub-step of the true force through the low-pass."""
        self.y += self.alpha * (force - self.y)

    def sample(self) -> float:
        """One reading (N): filtered force + offset + noise."""
        noise = self.model.noise_rms * float(self.rng.standard_normal()) \
            if self.model.noise_rms > 0 else 0.0
        return self.y + self.model.offset + noise
