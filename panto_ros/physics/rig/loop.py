"""Batch simulation of the whole virtual-rig loop: catenary, bridge, virtual rig.

The same objects and the same call order as the nodes in lockstep (catenary node,
``rig_bridge``, ``virtual_rig``), with no DDS in between: tare at park, the t0
handshake, then each tick wire -> command -> rig -> load cell -> force estimate -> line.
:func:`reference` is the pure simulation (``simulate()``) of the same case and
:func:`fidelity` compares the two (EN 50318's statistics of the force the catenary gets).
The sequence in full: docs/rig.md, "The batch rig loop".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from panto_ros.physics import quality
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.bridge import BridgeCore
from panto_ros.physics.rig.config import RigConfig
from panto_ros.physics.rig.envelope import Envelope
from panto_ros.physics.rig.plant import VirtualRig
from panto_ros.physics.simulation import CatenarySide, PantographSide, simulate

#: Hz, EN 50318 evaluates the contact force low-passed at 20 Hz (as validation/en50318.py)
FILTER_HZ = 20.0


@dataclass
class RigRun:
    """Time histories of a rig-loop run, one sample per tick from t_1 on."""

    time: np.ndarray
    position: np.ndarray
    force: np.ndarray          # N, the bridge's estimate (what the catenary gets)
    true_force: np.ndarray     # N, panhead-segment force in the virtual rig
    wire_z: np.ndarray         # m, the catenary's wire at the contact point
    segment_z: np.ndarray      # m, the actuator position
    command: np.ndarray        # m, the bridge's actuator command
    dt: float
    evaluation_window: tuple[float, float] | None
    tare: float = 0.0
    would_trip: dict | None = None  # first envelope violation (the run is not stopped)
    saturated: int = 0          # actuator sub-steps on a velocity or stroke limit
    extra: dict = field(default_factory=dict)

    def quality(self, which: str = 'force',
                filter_hz: float | None = FILTER_HZ) -> quality.QualityReport:
        """Quality report of ``force`` (or ``true_force``) over the evaluation window."""
        return quality.compute(getattr(self, which), self.position, time=self.time,
                               filter_hz=filter_hz, fs=1.0 / self.dt,
                               window=self.evaluation_window)


def summary(report: quality.QualityReport) -> dict:
    """Fm, s, max and min (N) of a quality report."""
    return {'fm': float(report.fm), 's': float(report.s), 'max': float(report.max),
            'min': float(report.min)}


def reference(pantograph, catenary, *, speed: float, dt: float = 1e-3,
              distance: float | None = None, filter_hz: float | None = FILTER_HZ) -> dict:
    """Fm, s, max, min of the pure simulation (the reference of the fidelity study)."""
    res = simulate(pantograph, catenary, speed=speed, dt=dt, distance=distance)
    return summary(res.quality(filter_hz=filter_hz))


def newest_arrived(inbox: list, tick: int):
    """Return the command a rig's driver reads at ``tick`` and the inbox left.

    ``inbox`` holds ``(arrival tick, answered sample, command)``: the driver takes the
    newest (by the sample it answers) of those arrived by its tick, as virtual_rig's
    newest-by-the-deadline, and drops it with every older one. The command is None when
    none had arrived (the rig holds the one before).
    """
    arrived = [c for c in inbox if c[0] <= tick]
    if not arrived:
        return None, inbox
    newest = max(arrived, key=lambda c: c[1])
    return newest[2], [c for c in inbox if c[1] > newest[1]]


def tare_and_close(core: BridgeCore, virtual: VirtualRig, pantograph, catenary,
                   rig: RigConfig, contact: PenaltyContact, *, speed: float, dt: float,
                   x0: float = 0.0):
    """Tare parked, then close the loop in static contact on the line's t0 wire.

    The rig loop's start without the approach (the reference's start): returns the
    rig's sample at t0, the line (CatenarySide) started under the t0 force the bridge
    sent, and its wire (z, v).
    """
    core.configure()
    s = virtual.reset(rig.park)
    while core.phase == 'taring':
        core.on_sample(s.t, s.load_cell, s.z, s.v)
        s = virtual.step(core.next_command(), core.command_velocity)
    line = CatenarySide(catenary, speed, dt, x0)
    f0 = PantographSide(pantograph, contact, dt).initial_force(0.0)
    zw, vw = line.start(f0)
    s = virtual.reset(zw)
    core.place(s.z)
    core.estimator.reset()
    core.phase = 'ready'
    f = core.on_sample(s.t, s.load_cell, s.z, s.v)
    core.sent(0, f)
    zw, vw = line.start(f)
    core.close_loop()
    return s, line, zw, vw


def run_loop(pantograph, catenary, rig: RigConfig, *, speed: float, dt: float = 1e-3,
             predictor: str | None = None, substeps: int = 4, seed: int = 0,
             distance: float | None = None, x0: float = 0.0,
             contact: PenaltyContact | None = None, line_copy=None,
             measured_acceleration: bool = False, pantograph_model=None,
             true_rig: RigConfig | None = None) -> RigRun:
    """Run the rig loop from static contact at ``x0`` over ``distance`` m.

    ``line_copy`` is a second instance of the catenary model for the bridge's shadow
    line (``predictor='line'``); the catenary itself is the line the train runs on.
    ``pantograph_model`` is the bridge's model of the pantograph (``predictor='model'``;
    default: a copy of ``pantograph``, the ideal identified model).
    ``true_rig`` is the rig the virtual rig simulates when it is not the one the bridge
    is told (``rig``): a wrong identification of the actuator, segment or load cell.
    The envelope is watched but does not stop the run: its first violation is
    reported as ``would_trip``.
    """
    contact = contact or PenaltyContact()
    kind = predictor or rig.predictor
    if kind == 'line' and line_copy is None:
        raise ValueError("predictor 'line' needs line_copy, a second catenary instance")
    if distance is None:
        distance = catenary.length - x0
    pantograph.set_speed(speed)
    virtual = VirtualRig(pantograph, true_rig or rig, dt, substeps=substeps, seed=seed,
                         contact=contact)
    core = BridgeCore(rig, dt, predictor=kind, catenary=line_copy, speed=speed, x0=x0,
                      speed_ramp=0.0, contact=contact,
                      pantograph=_model_of(pantograph, pantograph_model, speed, kind))
    s, line, zw, vw = tare_and_close(core, virtual, pantograph, catenary, rig, contact,
                                     speed=speed, dt=dt, x0=x0)
    watch = Envelope(rig.limits)
    n_steps = int(round(distance / (speed * dt)))
    out = np.empty((n_steps, 7))
    would = None
    for i in range(n_steps):
        u = core.on_wire(zw, vw, i, i)
        s = virtual.step(u, core.command_velocity)
        f = core.on_sample(s.t, s.load_cell, s.z, s.v,
                           s.accelerometer if measured_acceleration else None)
        if core.phase == 'tripped':  # watched only: keep the loop closed
            core.phase = 'running'
        if would is None:
            trip = watch.check(s.t, z=s.z, v=s.v, a=s.a, force=f)
            if trip is not None:
                would = trip.as_dict()
        core.sent(i + 1, f)
        zw, vw = line.advance(f)
        out[i] = (line.time, line.position, f, s.contact_force, zw, s.z, u)
    return RigRun(time=out[:, 0], position=out[:, 1], force=out[:, 2], true_force=out[:, 3],
                  wire_z=out[:, 4], segment_z=out[:, 5], command=out[:, 6], dt=dt,
                  evaluation_window=catenary.evaluation_window(), tare=core.estimator.tare,
                  would_trip=would, saturated=virtual.actuator.saturated,
                  extra={'watch': core.watch_report()})


def _model_of(pantograph, model, speed: float, kind: str):
    """Return the bridge's pantograph model: ``model``, or a copy of the rig's pantograph."""
    if kind != 'model':
        return None
    if model is None:
        import copy
        model = copy.deepcopy(pantograph)
    model.set_speed(speed)
    return model


#: The fidelity case of issue 9, on the models of ``panto_ros.commands.rig.FIDELITY_MODELS``
#: (loaded by the caller).
FIDELITY_CASE = {'speed_kmh': 250.0, 'damping': 0.7, 'segment_mass': 2.0, 'noise_rms': 0.5}


def errors_pct(run: dict, ref: dict) -> dict:
    """Relative errors (%) of Fm, s, max, min against the reference."""
    return {k: 100.0 * (run[k] - ref[k]) / ref[k] for k in ('fm', 's', 'max', 'min')}


def fidelity_case_rig(rig: RigConfig, delay: float, natural_hz: float,
                      case: dict | None = None) -> RigConfig:
    """Return the rig config with the fidelity case's actuator, segment and noise."""
    from dataclasses import replace
    case = {**FIDELITY_CASE, **(case or {})}
    out = rig.with_actuator(delay=float(delay), natural_hz=float(natural_hz),
                            damping=float(case['damping']))
    return out.with_values(segment_mass=float(case['segment_mass']),
                           load_cell=replace(out.load_cell, noise_rms=float(case['noise_rms'])))


def fidelity_run(pantograph, catenary, rig: RigConfig, delay: float, natural_hz: float,
                 predictor: str, *, line_copy=None, case: dict | None = None, seed: int = 0,
                 dt: float = 1e-3) -> dict:
    """One rig-loop run of the fidelity case: Fm, s, max, min and what limited it.

    ``pantograph`` and ``catenary`` are the case's models, fresh: the run advances
    them. ``line_copy``, a second instance of the catenary, is the bridge's shadow line
    (predictors ``line`` and ``model``).
    """
    case = {**FIDELITY_CASE, **(case or {})}
    r = fidelity_case_rig(rig, delay, natural_hz, case)
    window = catenary.evaluation_window()
    distance = window[1] + 20.0 if window else None
    run = run_loop(pantograph, catenary, r, speed=case['speed_kmh'] / 3.6,
                   predictor=predictor, seed=seed, dt=dt, line_copy=line_copy,
                   distance=distance)
    out = summary(run.quality())
    out['would_trip'] = run.would_trip
    out['saturated_substeps'] = run.saturated
    return out


def fidelity_reference(pantograph, catenary, case: dict | None = None,
                       dt: float = 1e-3) -> dict:
    """Run the pure simulation of the fidelity case (same distance as the rig runs)."""
    case = {**FIDELITY_CASE, **(case or {})}
    window = catenary.evaluation_window()
    distance = window[1] + 20.0 if window else None
    return reference(pantograph, catenary, speed=case['speed_kmh'] / 3.6, dt=dt,
                     distance=distance)


def session(pantograph, catenary, rig: RigConfig, *, speed: float, steps: int,
            dt: float = 1e-3, predictor: str | None = None, substeps: int = 4, seed: int = 0,
            idle: int = 10, x0: float = 0.0, contact: PenaltyContact | None = None,
            line_copy=None, command_lag: int = 0, pantograph_model=None,
            measured_acceleration: bool = False, true_rig: RigConfig | None = None,
            true_command_lag: int | None = None, echo: bool = False,
            adapt_lag: bool = False) -> dict:
    """Run the whole procedure as the nodes run it in lockstep, without DDS.

    configure (tare at park) -> ``idle`` samples inactive -> activate (approach,
    settle, t0 handshake, reposition onto the line's t0 wire and settle) -> ``steps``
    closed-loop steps. The calls and their order are those of
    ``rig_bridge`` with ``virtual_rig`` and ``catenary`` in lockstep; the returned
    ``force`` are the contact_force samples t_1..t_steps and ``t0_force`` the one at t0.
    ``measured_acceleration``: the bridge takes the segment acceleration from an
    accelerometer (the rig config's ``segment.accelerometer``) instead of estimating it.
    ``true_rig``: the rig simulated when it is not the one the bridge is told (``rig``).
    ``true_command_lag``: the samples after which a command acts at the rig when not
    ``command_lag``, the bridge's; ``echo``: the rig echoes the command it applied, and
    ``adapt_lag``: the bridge then counts on the measured lag (BridgeCore).
    """
    contact = contact or PenaltyContact()
    pantograph.set_speed(speed)
    virtual = VirtualRig(pantograph, true_rig or rig, dt, substeps=substeps, seed=seed,
                         contact=contact)
    core = BridgeCore(rig, dt, predictor=predictor, catenary=line_copy, speed=speed, x0=x0,
                      command_lag=command_lag, contact=contact, adapt_lag=adapt_lag,
                      pantograph=_model_of(pantograph, pantograph_model, speed,
                                           predictor or rig.predictor))
    line = CatenarySide(catenary, speed, dt, x0, ramp=rig.speed_ramp)
    lag = command_lag if true_command_lag is None else true_command_lag
    loop = _Lockstep(core, virtual, line, [(rig.park, core.command_velocity)] * lag,
                     measured_acceleration, echo)
    zw, vw, t0_sent, handshakes = loop.close(rig.park, idle)
    forces, wire = loop.run(zw, vw, steps)
    return {'force': forces, 'wire_z': wire, 't0_force': t0_sent,
            'tare': core.estimator.tare, 'handshakes': handshakes, 'phase': core.phase,
            'trip': core.trip.as_dict() if core.trip else None,
            'watch': core.watch_report(), 'command_lag': core.command_lag}


class _Lockstep:
    """The bridge, the virtual rig and the line, called as the nodes call them in lockstep."""

    def __init__(self, core: BridgeCore, virtual: VirtualRig, line: CatenarySide,
                 queue: list, measured_acceleration: bool, echo: bool = False):
        self.core, self.virtual, self.line = core, virtual, line
        self.queue = queue  # the commands on their way to the rig (``command_lag``)
        self.measured_acceleration = measured_acceleration
        self.echo = echo

    def rig_step(self, u: float):
        """Advance the rig one period under the command sent ``command_lag`` samples ago."""
        self.queue.append((u, self.core.command_velocity))
        applied = self.queue.pop(0)
        s = self.virtual.step(*applied)
        if self.echo and applied[0] is not None:
            # The state's echo, taken before its sample as rig_bridge takes them.
            self.core.echoed(s.t, s.z, applied[0])
        return s

    def on_sample(self, s) -> float:
        """Hand the bridge the rig's sample (the accelerometer's reading if it has one)."""
        return self.core.on_sample(s.t, s.load_cell, s.z, s.v,
                                   s.accelerometer if self.measured_acceleration else None)

    def close(self, park: float, idle: int):
        """Configure, ``idle`` samples inactive, activate, the t0 handshake, reposition.

        Returns the t0 wire state, the contact force sent at t0 and the handshakes.
        """
        core, line = self.core, self.line
        core.configure()
        self.virtual.reset(park)
        s = self.rig_step(core.next_command())
        inactive = 0
        handshakes = 0
        while True:
            self.on_sample(s)
            if core.phase == 'tripped':
                raise RuntimeError(f'tripped before the loop closed: {core.trip.reason}')
            if core.phase == 'inactive':
                inactive += 1
                if inactive == idle:
                    core.activate(s.z)
            if core.phase == 'ready' and core.repositioned:
                core.close_loop()
                zw, vw = core.t0_wire
                break
            if core.phase == 'ready':
                handshakes += 1
                t0_sent = core.t0_force
                core.sent(0, t0_sent)
                zw, vw = line.start(core.t0_force)
                if core.on_t0_wire(zw, vw):
                    break
            s = self.rig_step(core.next_command())
        return zw, vw, t0_sent, handshakes

    def run(self, zw: float, vw: float, steps: int):
        """Run ``steps`` closed-loop steps from the t0 wire; the forces and wire heights."""
        core, line = self.core, self.line
        forces = np.empty(steps)
        wire = np.empty(steps)
        u = core.on_wire(zw, vw, 0, 0)
        for n in range(1, steps + 1):
            s = self.rig_step(u)
            f = self.on_sample(s)
            forces[n - 1] = f
            core.sent(n, f)
            zw, vw = line.advance(f)
            wire[n - 1] = zw
            u = core.on_wire(zw, vw, n, n)
        return forces, wire


def wrong_rig_run(model, true_pantograph, catenary, rig: RigConfig, *, speed: float,
                  true_rig: RigConfig | None = None, distance: float | None = None,
                  seed: int = 0, dt: float = 1e-3) -> dict:
    """One 'model'-predictor run on a rig that is not what the bridge is told (issue 22).

    The bridge is told ``rig`` and the pantograph ``model``; the virtual rig simulates
    ``true_rig`` (default ``rig``) and ``true_pantograph``. ``catenary`` is a fresh line
    model: the run, its shadow copy and the pure simulation of ``true_pantograph`` (the
    reference) each take a copy. Default distance: to 20 m past the evaluation window.
    Returns the truth (the panhead-segment force) against the pure simulation
    (``truth``: Fm, s, max, min errors in %), the reported force (what the bridge sends,
    the monitor judges) against the truth (``reported``: the same, %), both summaries
    and the first envelope violation (``would_trip``, None if none), and the model
    watch's report (``watch``: its figures and degraded reasons).
    """
    import copy
    if distance is None:
        window = catenary.evaluation_window()
        distance = window[1] + 20.0 if window else None
    ref = reference(copy.deepcopy(true_pantograph), copy.deepcopy(catenary), speed=speed,
                    dt=dt, distance=distance)
    run = run_loop(copy.deepcopy(true_pantograph), copy.deepcopy(catenary), rig, speed=speed,
                   dt=dt, predictor='model', seed=seed, distance=distance,
                   line_copy=copy.deepcopy(catenary), pantograph_model=copy.deepcopy(model),
                   true_rig=true_rig)
    truth = summary(run.quality('true_force'))
    reported = summary(run.quality())
    return {'pure': ref, 'truth_summary': truth, 'reported_summary': reported,
            'truth': errors_pct(truth, ref), 'reported': errors_pct(reported, truth),
            'would_trip': run.would_trip, 'saturated_substeps': run.saturated,
            'watch': run.extra['watch']}


def frf_session(pantograph, rig: RigConfig, plan, *, dt: float = 1e-3, substeps: int = 4,
                seed: int = 0, idle: int = 10, contact: PenaltyContact | None = None,
                true_rig: RigConfig | None = None, max_samples: int | None = None,
                fault=None) -> dict:
    """Run rig_bridge's ``frf`` task as the nodes run it in lockstep, without DDS.

    configure (tare at park) -> ``idle`` samples inactive -> activate (approach to
    ``plan.z0``, settle) -> the stepped sine (:class:`.pantograph_id.SteppedSine` in
    :class:`BridgeCore`, one command per sample) -> ramp out to park, confirmed by the
    measured state, and the load cell read again there. ``fault``: called with the
    sample and the sample count, returns the sample the bridge gets (a test's way to
    play a faulty rig). Returns the measurement (None after a trip), the trip, whether
    the park was measured, the samples and the core.
    """
    contact = contact or PenaltyContact()
    virtual = VirtualRig(pantograph, true_rig or rig, dt, substeps=substeps, seed=seed,
                         contact=contact)
    core = BridgeCore(rig, dt, predictor='none', frf=plan)
    core.configure()
    s = virtual.reset(rig.park)
    s = virtual.step(core.next_command(), core.command_velocity)
    limit = max_samples or int(10 * (sum(4.0 / f + 2.0 * plan.max_dwell for f in plan.freqs)
                                     + 60.0) / dt)
    inactive = n = 0
    while n < limit:
        n += 1
        if fault is not None:
            s = fault(s, n)
        core.clock = n * dt
        core.on_sample(s.t, s.load_cell, s.z, s.v)
        if core.phase == 'inactive' and not core.ending:
            inactive += 1
            if inactive == idle:
                core.activate(s.z)
        core.supervise(n * dt)
        if core.ending and core.phase in ('inactive', 'tripped') and core.parked and (
                core.park_failed or (core.parked_measured and core.drift_done)):
            break
        s = virtual.step(core.next_command(), core.command_velocity)
    return {'measurement': core.frf_result, 'trip': core.trip.as_dict() if core.trip else None,
            'parked': core.parked_measured, 'park_failed': core.park_failed,
            'phase': core.phase, 'samples': n, 'core': core, 'tare': core.estimator.tare}
