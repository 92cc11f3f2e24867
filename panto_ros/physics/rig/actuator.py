"""The wire-segment actuator and the load cell of a rig, as the virtual rig models them.

Actuator: a position-controlled hydraulic or electric actuator seen from its command,
the way HIL pantograph rigs characterise theirs (Facchinetti et al., VSD 51(4), 2013:
a pure delay plus a second-order closed-loop response): the command is held between
samples (zero-order hold, as a controller's forward command is), delayed by ``delay``,
and followed by

    z'' = w_n^2 (u(t - delay) - z) - 2 zeta w_n z'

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


class Actuator:
    """Delay, second-order dynamics, velocity and stroke saturation, stepped by ``h``."""

    def __init__(self, model: ActuatorModel, h: float):
        if not h > 0:
            raise ValueError(f'sub-step must be > 0, got {h!r}')
        self.model = model
        self.h = float(h)
        self._phi, self._gam = second_order_update(model.omega, model.damping, self.h)
        # The 2x2 update as plain floats: a sub-step runs tens of times per sample in the
        # bridge's predictors, where numpy's per-call cost outweighs the arithmetic.
        (self._p00, self._p01), (self._p10, self._p11) = self._phi.tolist()
        self._g0, self._g1 = self._gam.tolist()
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

    def command(self, t: float, u: float) -> None:
        """Give the command ``u`` (m); it takes effect (before the delay) from time ``t`` on."""
        self._times.append(float(t))
        self._values.append(float(u))

    def _delayed(self, s: float) -> float:
        # Commands older than the newest one at or before s are never needed again.
        times, values = self._times, self._values
        i = len(times) - 1
        while i > 0 and times[i] > s:
            i -= 1
        if i > 0:
            del times[:i]
            del values[:i]
        return values[0]

    def substep(self) -> None:
        """Advance by one sub-step ``h``."""
        m = self.model
        u = self._delayed(self.t + 0.5 * self.h - m.delay)
        self.u_applied = u
        z0, v0 = self.z, self.v
        z = self._p00 * z0 + self._p01 * v0 + self._g0 * u
        v = self._p10 * z0 + self._p11 * v0 + self._g1 * u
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
