"""The coupled pantograph-catenary step, shared by the batch simulator and the nodes.

The step is partitioned into the two halves that run in different processes in the
HIL loop, and the batch simulator composes exactly the same halves, so a lockstep DDS
run reproduces ``simulate()`` value for value:

1. ``PantographSide.initial_force()``: the static contact force against the wire at
   its nominal height; published first (contact_force at t0).
2. ``CatenarySide.start(F0)``: the line settles under F0; its wire state at t0 is
   published (wire/excitation at t0).
3. ``PantographSide.start(z, v)``: the pantograph settles on that wire.
4. Each tick n -> n+1: ``PantographSide.advance(z_n, v_n, actuator)`` integrates the
   pantograph over the tick against the wire at t_n extrapolated linearly, and returns
   the contact force at t_n+1; ``CatenarySide.advance(F_n+1)`` moves the train by
   v dt and advances the line under that force, returning the wire at t_n+1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from panto_ros.physics import quality
from panto_ros.physics.catenary.base import Catenary
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.integrate import make_stepper
from panto_ros.physics.pantograph.base import Pantograph


class PantographSide:
    """The pantograph half of the coupled step (the ``pantograph_sim`` node's physics)."""

    def __init__(self, pantograph: Pantograph, contact: PenaltyContact, dt: float,
                 substeps: int = 4, exact: bool = True):
        self.pantograph = pantograph
        self.contact = contact
        self.stepper = make_stepper(pantograph, contact, dt, substeps, exact)
        self.dt = dt
        self.t = 0.0
        self.x = None
        self.force = 0.0

    def initial_force(self, z_wire0: float = 0.0) -> float:
        """Return the static contact force against the wire held at ``z_wire0``."""
        x = self.pantograph.static_state(z_wire0, self.contact.stiffness)
        return self.stepper.contact_force(x, z_wire0, 0.0)

    def start(self, z_wire: float, v_wire: float, t0: float = 0.0) -> float:
        """Settle statically on the wire as the line reports it; return the force."""
        self.t = t0
        self.x = self.pantograph.static_state(z_wire, self.contact.stiffness)
        self.force = self.stepper.contact_force(self.x, z_wire, v_wire)
        return self.force

    def advance(self, z_wire: float, v_wire: float, actuator: float = 0.0) -> float:
        """Advance one tick against the wire at the tick start; return the new force."""
        self.x = self.stepper.step(self.t, self.x, z_wire, v_wire, actuator)
        self.t += self.dt
        self.force = self.stepper.contact_force(self.x, z_wire + v_wire * self.dt, v_wire)
        return self.force

    def head(self) -> tuple[float, float]:
        """Panhead height and velocity now."""
        return self.pantograph.head(self.x)


class CatenarySide:
    """The line half of the coupled step (the ``catenary`` node's physics)."""

    def __init__(self, catenary: Catenary, speed: float, dt: float, x0: float = 0.0,
                 ramp: float = 0.0):
        if not speed >= 0:
            raise ValueError(f'train speed must be >= 0, got {speed!r}')
        if not ramp >= 0:
            raise ValueError(f'speed ramp distance must be >= 0, got {ramp!r}')
        # The train accelerates uniformly from rest to ``speed`` over ``ramp`` metres (a
        # rig's ramp-in), then runs at ``speed``; 0: at speed from t0 (the default).
        self.ramp = float(ramp)
        self.catenary = catenary
        self.speed = float(speed)
        self.dt = float(dt)
        self.x0 = float(x0)
        self.n = 0

    def position_at(self, n: int) -> float:
        """Train (contact point) position at step ``n`` (m)."""
        t = n * self.dt
        if self.ramp > 0 and self.speed > 0:
            t_ramp = 2.0 * self.ramp / self.speed
            if t < t_ramp:
                return self.x0 + 0.5 * self.speed / t_ramp * t * t
            return self.x0 + self.ramp + self.speed * (t - t_ramp)
        return self.x0 + self.speed * t

    @property
    def position(self) -> float:
        """Train (contact point) position along the track (m)."""
        return self.position_at(self.n)

    @property
    def speed_now(self) -> float:
        """Train speed now (m/s): ``speed`` once past the ramp."""
        if self.ramp > 0 and self.speed > 0:
            t_ramp = 2.0 * self.ramp / self.speed
            return self.speed * min(1.0, self.n * self.dt / t_ramp)
        return self.speed

    @property
    def time(self) -> float:
        """Simulated time of the line (s)."""
        return self.n * self.dt

    def start(self, static_force: float) -> tuple[float, float]:
        """Settle under ``static_force`` at the start position; return the wire state."""
        self.n = 0
        self.catenary.reset(self.x0, static_force)
        return self.catenary.wire()

    def advance(self, force: float) -> tuple[float, float]:
        """Advance one tick under ``force``; return the wire state at the new time."""
        self.n += 1
        self.catenary.step(self.dt, self.position, force)
        return self.catenary.wire()

    def finished(self, distance: float) -> bool:
        """Whether the train has covered ``distance`` metres or reached the line's end."""
        return (self.position - self.x0 >= distance - 1e-9
                or self.position >= self.catenary.length - 1e-9)


@dataclass
class SimulationResult:
    """Time histories of a batch run, one sample per tick from t_1 on."""

    time: np.ndarray
    position: np.ndarray
    force: np.ndarray
    head_z: np.ndarray
    head_v: np.ndarray
    wire_z: np.ndarray
    wire_v: np.ndarray
    speed: float
    dt: float
    initial_force: float
    evaluation_window: tuple[float, float] | None = None
    states: np.ndarray | None = field(default=None, repr=False)

    def quality(self, filter_hz: float | None = None,
                window: tuple[float, float] | None | str = 'default') -> quality.QualityReport:
        """Quality report; the window defaults to the line's evaluation window."""
        if window == 'default':
            window = self.evaluation_window
        return quality.compute(self.force, self.position, time=self.time,
                               filter_hz=filter_hz, fs=1.0 / self.dt, window=window)


def simulate(pantograph: Pantograph, catenary: Catenary, *, speed: float,
             distance: float | None = None, dt: float = 1e-3, substeps: int = 4,
             contact: PenaltyContact | None = None, x0: float = 0.0,
             actuator: Callable[[float], float] | None = None,
             record_states: bool = False, exact: bool = True) -> SimulationResult:
    """Run the coupled step from t0 until the train has covered ``distance`` metres.

    ``speed`` in m/s; ``distance`` defaults to the rest of the line from ``x0``;
    ``actuator(t)`` gives the actuator force (N) applied over the tick starting at t.
    ``exact`` uses the exact linear update for linear models (see integrate.py).
    """
    contact = contact or PenaltyContact()
    if distance is None:
        distance = catenary.length - x0
    if not distance > 0:
        raise ValueError(f'distance must be > 0, got {distance!r}')
    if speed <= 0:
        raise ValueError(f'speed must be > 0 for a run over a distance, got {speed!r}')
    if x0 + distance > catenary.length + 1e-9:
        raise ValueError(f'the line is {catenary.length:g} m long; cannot run '
                         f'{distance:g} m from {x0:g} m')
    pantograph.set_speed(speed)
    panto = PantographSide(pantograph, contact, dt, substeps, exact)
    line = CatenarySide(catenary, speed, dt, x0)
    f0 = panto.initial_force(0.0)
    zw, vw = line.start(f0)
    panto.start(zw, vw)
    n_steps = int(round(distance / (speed * dt)))
    out = np.empty((n_steps, 7))
    states = np.empty((n_steps, pantograph.n_state)) if record_states else None
    for i in range(n_steps):
        fa = actuator(panto.t) if actuator is not None else 0.0
        f = panto.advance(zw, vw, fa)
        zh, vh = panto.head()
        zw, vw = line.advance(f)
        out[i] = (line.time, line.position, f, zh, vh, zw, vw)
        if states is not None:
            states[i] = panto.x
    return SimulationResult(
        time=out[:, 0], position=out[:, 1], force=out[:, 2], head_z=out[:, 3],
        head_v=out[:, 4], wire_z=out[:, 5], wire_v=out[:, 6], speed=speed, dt=dt,
        initial_force=f0, evaluation_window=catenary.evaluation_window(), states=states)

