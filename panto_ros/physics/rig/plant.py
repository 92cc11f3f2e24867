"""The virtual rig: a pantograph pressing on a wire segment moved by an actuator.

What ``virtual_rig`` runs in place of the hardware, and what the batch loop runs in
its place (one object, so a lockstep node run equals the batch run). Per sample
period ``dt`` the rig takes the newest actuator command and advances ``substeps``
sub-steps; in each one:

1. the pantograph (any model, through ``PantographSide`` of the coupled step) is
   advanced against the lower of two surfaces, extrapolated linearly over the
   sub-step: the wire segment (height and velocity of the actuator) or the rig's upper
   stop of the panhead at ``pantograph_stop`` (at rest). Both touch through the same
   penalty contact, so the switch between them is continuous in position. The stop is
   what a rig's height limiter does: with the segment parked above it, the raised
   pantograph rests on the stop and the load cell reads no contact force;
2. the actuator (:class:`.actuator.Actuator`) is advanced;
3. the segment of mass m sits rigidly on the load cell on the actuator, so the force
   the segment puts on the cell, positive up, is ``F_c - m (a + g)``: contact force
   minus the segment's inertia and weight. The load cell filters it.

At the end of the period the rig publishes one load-cell reading (offset and noise
included) and the actuator state (position, velocity, acceleration) at t_n+1.
"""

from __future__ import annotations

from dataclasses import dataclass

from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.pantograph.base import Pantograph
from panto_ros.physics.rig.actuator import Actuator, LoadCell
from panto_ros.physics.rig.config import RigConfig
from panto_ros.physics.simulation import PantographSide

G = 9.80665  # m/s^2


@dataclass
class RigSample:
    """What the hardware reports at the end of one period."""

    t: float             # s, sample time
    load_cell: float     # N, load-cell reading (force on the cell, positive up)
    z: float             # m, segment height (actuator position)
    v: float             # m/s, segment velocity
    a: float             # m/s^2, segment acceleration
    contact_force: float  # N, the true force between panhead and segment (not measured)
    head_z: float        # m, panhead height (not measured)


class VirtualRig:
    """Pantograph + segment + actuator + load cell, stepped by ``dt`` in sub-steps."""

    def __init__(self, pantograph: Pantograph, rig: RigConfig, dt: float, *,
                 substeps: int = 4, seed: int = 0, contact: PenaltyContact | None = None,
                 gravity: bool = True):
        if substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps!r}')
        self.rig = rig
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.h = self.dt / self.substeps
        self.mass = rig.segment_mass
        self.g = G if gravity else 0.0
        self.contact = contact or PenaltyContact()
        self.side = PantographSide(pantograph, self.contact, self.h, substeps=1)
        self.actuator = Actuator(rig.actuator, self.h)
        self.cell = LoadCell(rig.load_cell, self.h, seed)
        self.stop = rig.pantograph_stop
        self.n = 0
        self.t = 0.0
        self.force = 0.0

    def _surface(self) -> tuple[float, float, bool]:
        z, v = self.actuator.z, self.actuator.v
        if z < self.stop:
            return z, v, True
        return self.stop, 0.0, False

    def reset(self, z_segment: float, t0: float = 0.0) -> RigSample:
        """Settle statically with the segment at rest at ``z_segment``; return the sample.

        Below the stop the pantograph is pressed on the segment (a loop starting in
        contact); above it, the pantograph rests on its stop (parked).
        """
        self.t = float(t0)
        self.n = 0
        self.actuator.reset(z_segment, t0)
        zw, _, on_segment = self._surface()
        f = self.side.start(zw, 0.0, t0)
        self.force = f if on_segment else 0.0
        self.cell.reset(self.force - self.mass * self.g)
        return self.sample()

    def sample(self) -> RigSample:
        """Return the reading and the state now (draws the load-cell noise)."""
        a = self.actuator
        return RigSample(self.t, self.cell.sample(), a.z, a.v, a.a, self.force,
                         self.side.head()[0])

    def step(self, command: float) -> RigSample:
        """Apply ``command`` (m) from now and advance one period; return the new sample."""
        act = self.actuator
        act.command(self.t, command)
        for _ in range(self.substeps):
            zw, vw, on_segment = self._surface()
            f = self.side.advance(zw, vw, 0.0)
            act.substep()
            self.force = f if on_segment else 0.0
            self.cell.filter(self.force - self.mass * (act.a + self.g))
        self.n += 1
        self.t = act.t
        return self.sample()
