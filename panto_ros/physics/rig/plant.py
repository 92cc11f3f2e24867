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

Faults (what ``virtual_rig`` plays to test the bridge's supervision): a :class:`Fault`
says which, from when and how much; :class:`FaultInjector` turns each sample into what
a rig with that fault publishes, and says when the actuator sticks (``VirtualRig.stuck``);
:class:`Truth` keeps what no sensor reports: the true contact force and segment motion.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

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
    n: int = 0           # sample index (t = n dt)
    head_v: float = 0.0  # m/s, panhead velocity (not measured)
    # m/s^2, the segment accelerometer's reading (without g): ``a``, or ``a`` through the
    # load cell's low-pass when the rig config's segment.accelerometer_filter says so
    accelerometer: float = 0.0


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
        self.actuator = Actuator(rig.actuator, self.h, period=self.dt)
        self.cell = LoadCell(rig.load_cell, self.h, seed)
        # The accelerometer through the load cell's conditioning low-pass (sub-step rate).
        self.accel_filtered = rig.accelerometer_filter == 'load_cell'
        self._a_cell = 0.0
        self.stop = rig.pantograph_stop
        self.n = 0
        self.t = 0.0
        self.force = 0.0
        #: The actuator is stuck: the segment stays where it is, whatever the command.
        self.stuck = False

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
        self._a_cell = 0.0
        return self.sample()

    def sample(self) -> RigSample:
        """Return the reading and the state now (draws the load-cell noise)."""
        a = self.actuator
        head_z, head_v = self.side.head()
        return RigSample(self.t, self.cell.sample(), a.z, a.v, a.a, self.force, head_z,
                         self.n, head_v, self._a_cell if self.accel_filtered else a.a)

    def step(self, command: float, velocity: float | None = None) -> RigSample:
        """Apply ``command`` (m) from now and advance one period; return the new sample.

        ``velocity`` (m/s): the command's velocity feed-forward (a position-velocity
        command interface), which makes the actuator interpolate it over the period.
        """
        act = self.actuator
        act.command(self.t, command, velocity)
        for _ in range(self.substeps):
            zw, vw, on_segment = self._surface()
            f = self.side.advance(zw, vw, 0.0)
            if self.stuck:
                # A seized actuator (a jammed valve, a brake): the segment keeps its
                # height and the pantograph presses on it as on a fixed wire.
                act.t += act.h
                act.v = act.a = 0.0
            else:
                act.substep()
            self.force = f if on_segment else 0.0
            self.cell.filter(self.force - self.mass * (act.a + self.g))
            self._a_cell += self.cell.alpha * (act.a - self._a_cell)
        self.n += 1
        self.t = act.t
        return self.sample()


# --- a pantograph other than the one the bridge is told ------------------------------

#: The lumped parameters :func:`perturbed_pantograph` scales, per stage (body).
PERTURBED = ('masses', 'stiffness', 'damping')


def perturbed_pantograph(pantograph, factors: dict):
    """Return a copy of a lumped pantograph with some of its parameters scaled.

    ``factors`` maps ``'<parameter>.<stage>'`` to a factor (> 0): parameter one of
    :data:`PERTURBED`, stage a body name of the model (``head``, ``frame``,
    ``upper_frame``...), its index from 0 (the lowest body) or ``'*'`` for every body;
    e.g. ``{'masses.head': 1.15, 'stiffness.head': 0.8, 'damping.frame': 2.0}``. The
    element of stage i joins body i to the one below it (the roof for body 0), so
    ``stiffness.head`` is the head suspension. A zero parameter stays zero. The static
    force, the stroke ends and gravity are kept: this is the pantograph on the rig off
    from its model, not another pantograph.
    """
    from panto_ros.physics.pantograph.lumped import LumpedPantograph
    if not isinstance(pantograph, LumpedPantograph):
        raise ValueError(f'perturbed_pantograph takes a lumped pantograph (masses, springs '
                         f'and dampers), got {type(pantograph).__name__} '
                         f'{getattr(pantograph, "name", "")!r}')
    values = {k: np.array(getattr(pantograph, k), dtype=float) for k in PERTURBED}
    names = list(pantograph.dof_names)
    for key, factor in factors.items():
        what, sep, stage = str(key).partition('.')
        if not sep or what not in PERTURBED:
            raise ValueError(f'perturbation {key!r}: expected "<parameter>.<stage>" with '
                             f'parameter one of {", ".join(PERTURBED)}')
        factor = float(factor)
        if not (math.isfinite(factor) and factor > 0.0):
            raise ValueError(f'perturbation {key!r}: the factor must be > 0, got {factor!r}')
        if stage == '*':
            idx = list(range(len(names)))
        elif stage in names:
            idx = [names.index(stage)]
        elif stage.isdigit() and int(stage) < len(names):
            idx = [int(stage)]
        else:
            raise ValueError(f'perturbation {key!r}: stage {stage!r} is not a body of '
                             f'{pantograph.name!r} ({", ".join(names)}, an index or *)')
        values[what][idx] *= factor
    out = LumpedPantograph(values['masses'], values['stiffness'], values['damping'],
                           pantograph.static_force, actuated_body=pantograph.actuated_body,
                           gravity=pantograph.gravity, name=pantograph.name,
                           body_names=tuple(names), stroke_end=pantograph.stroke_end)
    return out


def stage_factors(pantograph, head: tuple[float, float, float] = (1.0, 1.0, 1.0),
                  frame: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> dict:
    """Factors of :func:`perturbed_pantograph` for the top and lowest bodies of a chain.

    ``head`` and ``frame`` are (mass, stiffness, damping) factors of the top body (the
    panhead) and of the lowest (the frame); factors of 1 are left out, so an unchanged
    pantograph gives {}. On a one-body chain both name the same body.
    """
    n = len(getattr(pantograph, 'dof_names', ())) or 1
    out = {}
    for stage, values in ((str(n - 1), head), ('0', frame)):
        for what, f in zip(PERTURBED, values):
            if float(f) != 1.0:
                key = f'{what}.{stage}'
                out[key] = out.get(key, 1.0) * float(f)
    return out


def wrong_rig(rig: RigConfig, *, delay: float | None = None, natural_hz: float | None = None,
              damping: float | None = None, segment_mass: float | None = None) -> RigConfig:
    """Return the rig config with the actuator and segment values given (None: kept).

    The rig a virtual rig simulates when it is not the one the bridge is told: a wrong
    identification of the actuator, or a heavier segment than the data sheet's.
    """
    changes = {k: float(v) for k, v in (('delay', delay), ('natural_hz', natural_hz),
                                        ('damping', damping)) if v is not None}
    out = rig.with_actuator(**changes) if changes else rig
    if segment_mass is not None:
        out = out.with_values(segment_mass=float(segment_mass))
    return out


# --- faults --------------------------------------------------------------------------

#: The faults a virtual rig plays (virtual_rig's ``fault`` parameter; '' is none).
FAULTS = {
    'load_cell_stale': 'the load cell stops publishing',
    'nan_force': 'the load cell publishes NaN',
    'stuck': 'the actuator stops following: the segment stays where it is',
    'sign_flip': "the load cell's sign is flipped",
    'state_dropped': 'the actuator state stops publishing',
    'offset_drift': "the load cell's offset drifts at fault_value N/s",
    'burst': 'samples are withheld for fault_value s, then published at once',
    'stall': "publishing stalls for fault_value s while the rig's time runs on",
    'freeze': "the rig's driver stalls for fault_value s: it publishes nothing and reads "
              'no command (the actuator holds the last one it read) while its time runs '
              'on, then takes the newest command',
}
#: The faults that need ``fault_value``, and what it is.
FAULT_VALUES = {'offset_drift': 'the drift rate (N/s, not 0)',
                'burst': 'how long samples are withheld (s, > 0)',
                'stall': 'how long publishing stalls (s, > 0)',
                'freeze': 'how long the driver stalls (s, > 0)'}
#: What ``fault_at_s`` counts from: the rig's start, the segment's first move down from
#: its start height (the approach), or the panhead's first contact with the segment (so a
#: test can place a fault in the approach or the closed loop whatever the start-up took).
FAULT_FROM = ('start', 'approach', 'contact')
#: True contact force (N) above which the panhead touches the segment.
CONTACT_N = 1.0
#: m, how far below its start height the segment has moved when the approach has begun.
APPROACH_M = 1e-3


def check_fault(kind: str, at_s: float, value: float, since: str = 'start') -> str | None:
    """Return why a fault setting is refused, naming the parameter; None if it is sound."""
    if kind not in ('', *FAULTS):
        return (f'fault {kind!r} is unknown; known: "" (none), {", ".join(FAULTS)}')
    if not (math.isfinite(at_s) and at_s >= 0.0):
        return f'fault_at_s must be a time >= 0 s (rig time of the onset), got {at_s!r}'
    if not math.isfinite(value):
        return f'fault_value must be finite, got {value!r}'
    if since not in FAULT_FROM:
        return f'fault_from {since!r} is not one of {", ".join(FAULT_FROM)}'
    if not kind:
        if at_s or value:
            return ('fault_at_s and fault_value need a fault (fault is "", none); got '
                    f'fault_at_s={at_s!r}, fault_value={value!r}')
        return None
    need = FAULT_VALUES.get(kind)
    if need is None and value:
        return f'fault {kind!r} takes no fault_value, got {value!r}'
    if need is not None:
        if kind == 'offset_drift' and value == 0.0:
            return f'fault {kind!r} needs fault_value: {need}'
        if kind != 'offset_drift' and not value > 0.0:
            return f'fault {kind!r} needs fault_value: {need}; got {value!r}'
    return None


@dataclass(frozen=True)
class Fault:
    """Which fault, its onset ``at_s`` (rig time, s, counted ``since``) and its value."""

    kind: str = ''
    at_s: float = 0.0
    value: float = 0.0
    since: str = 'start'

    def __post_init__(self):
        reason = check_fault(self.kind, self.at_s, self.value, self.since)
        if reason:
            raise ValueError(reason)


@dataclass
class Outgoing:
    """One sample as a faulty rig publishes it (None / False: that stream sends nothing)."""

    sample: RigSample
    load_cell: float | None
    state: bool = True
    imu: bool = True


class FaultInjector:
    """What a rig with ``fault`` publishes of each sample, and whether its actuator sticks.

    ``process`` takes the samples in order and returns what goes out for each, in order:
    usually one :class:`Outgoing`; none while a burst withholds or a stall drops them;
    all the withheld ones (with their own stamps) and the new one when a burst ends. The
    single-stream faults (stale, NaN, stuck, sign flip, dropped state, drift) last from
    the onset to the end; a burst and a stall happen once.
    """

    def __init__(self, fault: Fault | None = None):
        self.fault = fault or Fault()
        #: Rig time (s) of the onset; None until it is known (``since='contact'``).
        self.onset: float | None = None
        if self.fault.kind and self.fault.since == 'start':
            self.onset = self.fault.at_s
        self.contact_t: float | None = None
        self._start_z: float | None = None  # the segment's height at the first sample
        self.began: float | None = None  # time of the first sample the fault touched
        self.withheld = 0   # samples a burst held back (then published)
        self.dropped = 0    # samples a stall never published
        self._held: list[Outgoing] = []
        self._window_over = False

    def active(self, t: float) -> bool:
        """Whether the fault has begun at rig time ``t``."""
        return self.onset is not None and t >= self.onset - 1e-9

    def holds_command(self, t: float) -> bool:
        """Whether the driver reads no command for the period ending at rig time ``t``."""
        f = self.fault
        return (f.kind == 'freeze' and self.active(t) and not self._window_over
                and t < self.onset + f.value - 1e-9)

    @property
    def stuck(self) -> bool:
        """Whether the actuator is seized now (from the onset of a 'stuck' fault)."""
        return self.fault.kind == 'stuck' and self.began is not None

    def process(self, s: RigSample) -> list[Outgoing]:
        """Return what goes out for sample ``s`` (see the class docstring)."""
        f = self.fault
        if f.kind and self.contact_t is None and s.contact_force > CONTACT_N:
            self.contact_t = s.t
            if f.since == 'contact':
                self.onset = s.t + f.at_s
        if self._start_z is None:
            self._start_z = s.z
        elif f.since == 'approach' and self.onset is None and s.z < self._start_z - APPROACH_M:
            self.onset = s.t + f.at_s
        out = Outgoing(s, s.load_cell)
        if not self.active(s.t):
            return [out]
        if self.began is None:
            self.began = s.t
        kind = f.kind
        if kind in ('burst', 'stall', 'freeze'):
            if self._window_over:
                return [out]
            if s.t < self.onset + f.value - 1e-9:
                if kind == 'burst':
                    self._held.append(out)
                    self.withheld += 1
                else:
                    self.dropped += 1
                return []
            self._window_over = True
            held, self._held = self._held, []
            return [*held, out]
        if kind == 'load_cell_stale':
            out.load_cell = None
        elif kind == 'nan_force':
            out.load_cell = math.nan
        elif kind == 'sign_flip':
            out.load_cell = -s.load_cell
        elif kind == 'state_dropped':
            out.state = False
        elif kind == 'offset_drift':
            out.load_cell = s.load_cell + f.value * (s.t - self.onset)
        return [out]

    def report(self) -> dict:
        """Return the fault as played: kind, value, the onset asked and when it began."""
        f = self.fault
        return {'fault': f.kind, 'description': FAULTS.get(f.kind, 'none'),
                'fault_at_s': f.at_s, 'fault_from': f.since, 'fault_value': f.value,
                'onset_s': self.onset, 'began_s': self.began,
                'first_contact_s': self.contact_t, 'withheld_samples': self.withheld,
                'dropped_samples': self.dropped}


class Truth:
    """What the rig's sensors do not report: the true contact force and segment motion.

    ``add`` takes every plant sample (published or not); ``after`` marks those from a
    fault's onset on, so the figures after it are kept apart. With ``force_limit`` (N)
    it also keeps the longest time the true force stayed above it, and how often.
    """

    def __init__(self, force_limit: float = math.inf):
        self.force_limit = float(force_limit)
        self.over_s = 0.0        # longest time above force_limit (s)
        self.over_count = 0      # times the true force went above it
        self._over_from: float | None = None
        self.samples = 0
        self.force_max = -math.inf
        self.force_max_t = math.nan
        self.speed_max = 0.0
        self.speed_max_after = 0.0
        self.force_max_after = -math.inf
        self.last: RigSample | None = None
        self._prev_t = 0.0

    def add(self, s: RigSample, after: bool = False) -> None:
        """Take one sample."""
        self.samples += 1
        self.last = s
        if s.contact_force > self.force_max:
            self.force_max, self.force_max_t = s.contact_force, s.t
        if s.contact_force > self.force_limit:
            if self._over_from is None:
                self._over_from = s.t
                self.over_count += 1
            self.over_s = max(self.over_s, s.t - self._over_from + (s.t - self._prev_t))
        else:
            self._over_from = None
        self._prev_t = s.t
        speed = abs(s.v)
        if speed > self.speed_max:
            self.speed_max = speed
        if after:
            if speed > self.speed_max_after:
                self.speed_max_after = speed
            if s.contact_force > self.force_max_after:
                self.force_max_after = s.contact_force

    def report(self) -> dict:
        """Return the true figures of the run (None where no sample was taken)."""
        last = self.last

        def value(x):
            return x if math.isfinite(x) else None
        return {'samples': self.samples,
                'max_contact_force_n': value(self.force_max),
                'max_contact_force_t_s': value(self.force_max_t),
                'max_contact_force_after_onset_n': value(self.force_max_after),
                'over_force_limit_count': self.over_count,
                'over_force_limit_longest_s': self.over_s,
                'max_segment_speed_mps': self.speed_max,
                'max_segment_speed_after_onset_mps': self.speed_max_after,
                'final_t_s': last.t if last else None,
                'final_segment_z_m': last.z if last else None,
                'final_segment_v_mps': last.v if last else None,
                'final_contact_force_n': last.contact_force if last else None,
                'final_panhead_z_m': last.head_z if last else None}
