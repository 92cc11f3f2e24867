"""rig_bridge: a physical rig in place of pantograph_sim (a lifecycle node).

Catenary side: exactly the contract of pantograph_sim (``contact_force`` out,
``wire/excitation`` in). Hardware side: ros2_control's conventions (``rig/load_cell``,
``rig/actuator/state``, ``rig/actuator/command``), so a ros2_control rig connects by
remapping; signs, units and frames: the rig hardware side in panto_ros.nodes.common
(with the optional command echo). The physics is
:class:`panto_ros.physics.rig.bridge.BridgeCore`, the object the batch rig loop uses, so a
lockstep run equals ``physics.rig.loop``. The limits are read-only at run time; a trip or
``rig/estop`` parks the segment on this node's clock. Lifecycle, envelope, trips and
modes: docs/rig.md, "The rig_bridge node". The ``frf`` task (``task: frf``) closes no
loop: it brings the segment to contact, runs the pantograph's stepped sine (``panto rig
frf``) under the same supervision, parks and writes the measurement (``frf_path``).
"""

from __future__ import annotations

from collections import deque
import dataclasses
import gc
import json
import math
import re
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from panto_ros.config import load_rig
from panto_ros.nodes.common import (
    COMMAND_QOS,
    DIAGNOSTICS_QOS,
    ERROR,
    LATCHED_QOS,
    OK,
    WARN,
    WIRE_JOINT,
    conditions_met,
    echo_joint,
    run_node,
    stamp_ns,
    status,
    status_name,
    step_ns,
    step_of,
    stream_qos,
    take_all,
    to_stamp,
    write_json,
)
from panto_ros.nodes.loops import YoungCollector, freeze_heap
from panto_ros.nodes.params import (
    RIG_BRIDGE,
    declare,
    descriptor,
    deviation_of,
    limit_rows,
    parse_overrides,
    parse_wait_for,
)
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.params import ConfigError
from panto_ros.physics.rig.bridge import BridgeCore
from panto_ros.physics.rig.config import RigConfig
from panto_ros.physics.rig.envelope import Trip
from panto_ros.physics.rig.plant import G
from panto_ros.physics.rig.supervision import RigClock

#: Exit code of rig_bridge after a trip (once parked, as measured).
EXIT_TRIPPED = 3
#: Exit code when the measured state did not confirm a park in time: the actuator
#: position is unknown (after a trip or at the end of a run).
EXIT_NOT_PARKED = 7
#: Exit code of an autostarting rig_bridge whose configure was refused (the reason is logged).
EXIT_CONFIG = 2
SUPERVISE_S = 0.005
#: A sample this many periods older than the rig's time is part of a backlog: it
#: commands nothing (the timer does, as when samples stop).
BACKLOG_PERIODS = 5
#: Wire states taken at once when answering the newest (a bound, not a buffer).
WIRE_DRAIN = 64

HINTS = {
    'activate': 'configure first (it loads the rig config and tares the load cell)',
    'deactivate': 'only an active bridge can be deactivated',
    'cleanup': 'deactivate first (the bridge parks the segment on deactivate)',
    'configure': 'clean up first (a configured bridge is configured again after cleanup)',
}


def limit_parameters(rig: RigConfig) -> dict:
    """Return the envelope as ``limits.<name>`` parameter values."""
    return {f'limits.{k}': float(v) for k, v in rig.limits_dict().items()}


class RigBridge(LifecycleNode):
    """Catenary <-> rig hardware, with compensation, inertia correction and an envelope."""

    #: As PantoNode (run_node): user errors at start besides ConfigError and friends,
    #: and the executor it needs (any).
    start_errors: tuple = ()
    needs_wait_set = False

    def __init__(self):
        super().__init__('rig_bridge')
        self.done = False
        self.exit_code = 0
        self.activity = 0
        self.cfg = cfg = declare(self, RIG_BRIDGE)
        self.mode = cfg.mode
        self.task = cfg.task
        self.rate = cfg.rate_hz
        self.dt = 1.0 / self.rate
        self.rig_name = cfg.rig
        # The limits are fixed when the node starts: read-only parameters from the config.
        self.rig_config = load_rig(self.rig_name)
        for row in limit_rows(self.rig_config.limits_dict()):
            self.declare_parameter(row.name, row.default, descriptor(row))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.joint = cfg.joint
        self.echo_joint = echo_joint(self.joint)
        self._state_names = None  # the state's joint names, and the columns of the
        self._state_cols = (0, None)  # joint and of its command echo (None: no echo)
        # Build the physics once now, so configure (which rebuilds it) does not spend its
        # first import of scipy holding the executor.
        BridgeCore(self.rig_config, self.dt, predictor='taylor')
        self.n_steps = int(round(cfg.duration_s * self.rate)) if cfg.duration_s > 0 else None

        self._create_streams()
        self._msg_force = WrenchStamped()
        self._msg_force.header.frame_id = cfg.frame_id
        self._msg_cmd = Float64MultiArray()
        self._init_loop_state()
        self._init_ride_through()
        self.create_timer(self.dt, self._tick)
        self.create_timer(SUPERVISE_S, self._supervise)
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        self._publish_status('node started: unconfigured')
        # The compiled predictors now (numba's import and cache, about 1 s), once the
        # status is out: in configure they held the executor 920 ms and the rig's
        # samples were dropped; before the status, a Ctrl-C then left no rig/status.
        from panto_ros.physics.catenary import kernels
        from panto_ros.physics.rig import kernels as rig_kernels
        kernels.warm_up()
        rig_kernels.warm_up()
        self._supervised_at = self._ran_at = time.monotonic()  # not a stall of the loop
        self.get_logger().info(
            f'{self.mode} at {self.rate:g} Hz, rig {self.rig_config.name!r}; envelope '
            f'{json.dumps(self.rig_config.limits_dict())}; waiting for configure')
        self._autostart = 'configure' if cfg.autostart else None
        self.conditions = parse_wait_for(cfg.wait_for)
        if self.task == 'frf':
            # Nothing subscribes contact_force in the frf task (no catenary): the default
            # condition on it would hold autostart for ever.
            self.conditions = [c for c in self.conditions
                               if c[0].lstrip('/') != 'contact_force']

    def _create_streams(self) -> None:
        """Create the catenary-side and hardware-side topics and the services."""
        qos = stream_qos(self.mode)
        hw_qos = qos
        if self.mode == 'realtime':
            # Deep enough for the samples of the longest stall the bridge rides, so that
            # after it every sample is still there to be taken, in stamp order.
            depth = int(self.rate * self.rig_config.limits.bridge_stall) + 16
            hw_qos = QoSProfile(history=qos.history, depth=max(qos.depth, depth),
                                reliability=qos.reliability, durability=qos.durability)
        self.pub_force = self.create_publisher(WrenchStamped, 'contact_force', qos)
        self.pub_cmd = self.create_publisher(Float64MultiArray, 'rig/actuator/command',
                                             COMMAND_QOS)
        self.pub_status = self.create_publisher(String, 'rig/status', LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        self.sub_wire = self.create_subscription(JointState, 'wire/excitation',
                                                 self._on_wire, qos)
        self.sub_cell = self.create_subscription(WrenchStamped, 'rig/load_cell',
                                                 self._on_cell, hw_qos)
        self.sub_state = self.create_subscription(JointState, 'rig/actuator/state',
                                                  self._on_state, hw_qos)
        self.accelerometer = self.rig_config.accelerometer
        self.sub_imu = None
        if self.accelerometer:
            self.sub_imu = self.create_subscription(Imu, 'rig/segment/imu', self._on_imu,
                                                    hw_qos)
        self.srv_estop = self.create_service(Trigger, 'rig/estop', self._on_estop)
        self._orig_change_state = self._service_change_state.callback
        self._service_change_state.callback = self._guarded_change_state

    def _init_loop_state(self) -> None:
        """Start the loop empty: no samples, no handshake, zero counters, fresh clocks."""
        self.core: BridgeCore | None = None
        self.cell = None     # (stamp ns, force, arrival monotonic)
        self.state = None    # (stamp ns, z, v, arrival monotonic)
        self.states: deque = deque(maxlen=256)  # recent states, to pair with a cell's stamp
        self.accel = None    # (stamp ns, a m/s^2 without g, arrival monotonic)
        self._processed = -1
        self._answered = True
        self._handshake = False
        self._handshake_at = 0.0
        self.loop_n = None   # line step of the last contact_force sent
        self._force_sent = 0.0  # N, the last contact_force sent (held over a gap)
        self.closed_steps = 0  # closed-loop steps of the last run
        self._wire_step = 0  # line step of the last wire state used
        self.run_complete = False
        self.bad_samples = 0
        self.samples = 0
        self.refusals: list[str] = []
        self.trips: list[dict] = []
        self._exit_after_park = False
        self._stop_deadline = None  # after SIGINT/SIGTERM: the park's deadline (wind_down)
        self._frf_noted = False
        self._frf_written = False
        self._last_phase = None
        self._last_cmd_at = time.monotonic()
        self._sample_cmd_at = -math.inf  # the last command a hardware sample asked for
        self._created = time.monotonic()
        self._transition_at = self._created
        self._supervised_at = self._created

    def _init_ride_through(self) -> None:
        """Start the records of what the bridge rides: ages, stalls, bursts, GC pauses."""
        self.max_ages: dict[str, float] = {}  # realtime: oldest sample seen per stream (s)
        self.max_gaps: dict[str, float] = {}  # longest supervisor period per phase (s)
        # What the bridge rode (or not): its own stalls, hardware bursts, skipped steps.
        self.stalls: list[dict] = []
        self.bursts: list[dict] = []
        self.silences: list[dict] = []  # outside the loop: the rig sent nothing a while
        self.skipped_steps = 0
        self.repeated_samples = 0
        self.superseded_wires = 0  # realtime: wire states a newer one made unneeded
        self.degraded_reasons: list[str] = []
        self._resumed_at = self._created
        self._ran_at = self._created  # when a callback of this node last ran (_ran)
        self._cpu_at = time.thread_time()
        # The collector's pauses, by generation: a stall this node's own CPU time calls
        # busy may be one of them.
        self.gc_pauses = {0: [0, 0.0], 1: [0, 0.0], 2: [0, 0.0]}  # count, longest s
        self.gc = YoungCollector()
        self._gc_start = None
        gc.callbacks.append(self._on_gc)
        self._last_gap = 0.0
        self._gaps: deque = deque(maxlen=400)  # (clock, gap) of the supervisor, 2 s or so
        self._close_key = None  # cell stamp (ns) at which the loop closed: line step 0
        self._prev_cell = None  # (stamp ns, arrival, CPU time) of the previous load cell
        self.rig_clock = RigClock()  # the rig's time on this clock, from the freshest samples
        self.backlog_samples = 0  # samples taken too late to command (outside the loop)
        self._bunch = 0  # in a burst: the samples sent with its first
        self._bunch_base = 0.0
        self._bunch_max = 0
        self._park_logged = False
        self._confirmed_at = None
        self._drift_note = None

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == 'start':
            self._gc_start = time.perf_counter()
        elif self._gc_start is not None:
            took = time.perf_counter() - self._gc_start
            rec = self.gc_pauses[info.get('generation', 2)]
            rec[0] += 1
            rec[1] = max(rec[1], took)

    # --- PantoNode protocol (run_node) --------------------------------------------------

    def idle(self) -> None:
        """Nothing beyond the timers."""

    # --- parameters ---------------------------------------------------------------------

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name.startswith('limits.'):
                return SetParametersResult(
                    successful=False,
                    reason=f'{p.name} comes from the rig config and is read-only at run '
                           'time; edit the rig config and restart the node')
        return SetParametersResult(successful=True)

    # --- lifecycle ----------------------------------------------------------------------

    def _refuse(self, text: str) -> None:
        self.refusals.append(text)
        self.get_logger().error(text)
        self._publish_status(text)

    def _guarded_change_state(self, req, resp):
        self.activity += 1
        sm = self._state_machine
        available = sm.available_transitions
        labels = {t[1] for t in available}
        ids = {t[0] for t in available}
        label = req.transition.label
        if (label and label not in labels) or (not label and req.transition.id not in ids):
            asked = label or f'id {req.transition.id}'
            names = sorted(labels)
            hint = HINTS.get(label, '')
            self._refuse(f'transition {asked!r} refused: rig_bridge is '
                         f'{sm.current_state[1]}; possible now: {", ".join(names)}'
                         + (f'; {hint}' if hint else ''))
            resp.success = False
            return resp
        try:
            return self._orig_change_state(req, resp)
        finally:
            self._transition_at = time.monotonic()

    def on_configure(self, state) -> TransitionCallbackReturn:
        """Load the rig config, command park, start the tare."""
        try:
            rig = load_rig(self.rig_name)
        except ConfigError as exc:
            self._refuse(f'configure refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        if rig.accelerometer != self.accelerometer:
            self._refuse("configure refused: the rig config's segment.accelerometer changed "
                         'since the node started (it decides the subscriptions); restart '
                         'the node')
            return TransitionCallbackReturn.FAILURE
        if limit_parameters(rig) != limit_parameters(self.rig_config):
            self._refuse("configure refused: the rig config's limits changed since the node "
                         'started (they are read-only at run time); restart the node')
            return TransitionCallbackReturn.FAILURE
        cfg = self.cfg
        kind = cfg.predictor or rig.predictor
        plan = None
        try:
            if self.task == 'frf':
                # No line and no pantograph model: the frf task predicts nothing.
                kind, catenary, pantograph = 'none', None, None
                plan = self._frf_plan(rig)
            else:
                catenary, pantograph = self._models(kind)
            # A shadow line the predictor cannot restore is refused here too (LinePredictor).
            core = BridgeCore(rig, self.dt, predictor=kind, catenary=catenary,
                              speed=cfg.speed_kmh / 3.6, x0=cfg.start_position,
                              command_lag=(cfg.command_lag if cfg.command_lag >= 0
                                           else 1 if self.mode == 'realtime' else 0),
                              pantograph=pantograph,
                              contact=PenaltyContact(cfg.contact_stiffness),
                              clocked=self.mode == 'realtime', frf=plan,
                              adapt_lag=cfg.adapt_command_lag)
        except ConfigError as exc:
            self._refuse(f'configure refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        self.rig_config = rig
        self.core = core
        self._frf_noted = False
        self.core.configure(self.state[1] if self.state is not None else None)
        self.loop_n = None
        self._handshake = False
        self.run_complete = False
        self._answered = True
        freeze_heap()
        if self.mode == 'realtime':
            # No full collection inside the loop (freeze_heap's own took 23 ms here): the
            # supervision timer collects the young generations (loops.YoungCollector).
            self.gc.start()
        # The watch of the rig's samples starts afresh with the first one taken after this
        # transition. Configure took 110-157 ms in this executor (the models, the heap's
        # freeze) while the reader kept its newest 116 samples (bridge_stall + 16), so the
        # older ones were dropped here, and their stamps jumped by up to 41 ms: taken for
        # the rig's silence, it degraded 2 of 6 clean runs (2026-12-24).
        self._prev_cell = None
        self.get_logger().info(f'configured: rig {rig.name!r}, predictor {kind}; taring the '
                               f'load cell over {rig.tare_samples} samples at park '
                               f'({rig.park * 1e3:.0f} mm)')
        self._phase_changed()
        return TransitionCallbackReturn.SUCCESS

    def _frf_plan(self, rig: RigConfig):
        """Return the stepped sine's plan from the frf_* parameters; ConfigError naming one."""
        from panto_ros.physics.rig import pantograph_id as pid
        cfg = self.cfg
        try:
            plan = pid.default_plan(cfg.frf_z0, cfg.frf_fmin, cfg.frf_fmax, cfg.frf_points,
                                    max_amplitude=cfg.frf_max_amplitude,
                                    force_share=cfg.frf_force_share)
            plan.check(rig)
        except ValueError as exc:
            raise ConfigError(f'frf task (frf_z0, frf_fmin, frf_fmax, frf_points, '
                              f'frf_max_amplitude, frf_force_share): {exc}') from None
        return plan

    def _models(self, kind: str):
        """Load the shadow line and the pantograph model the predictor ``kind`` needs."""
        cfg = self.cfg
        catenary = pantograph = None
        if kind in ('line', 'model'):
            if not cfg.catenary:
                raise ConfigError(f'predictor {kind!r} needs the catenary parameter (the '
                                  'catenary config the catenary node runs)')
            from panto_ros.config import load_catenary
            catenary = load_catenary(cfg.catenary, parse_overrides(cfg.line_overrides) or None,
                                     **deviation_of(cfg))
        if kind == 'model':
            if not cfg.pantograph:
                raise ConfigError("predictor 'model' needs the pantograph parameter (the "
                                  'config or identified model of the pantograph on the rig)')
            from panto_ros.config import load_pantograph
            pantograph = load_pantograph(cfg.pantograph)
            pantograph.set_speed(cfg.speed_kmh / 3.6)
        return catenary, pantograph

    def on_activate(self, state) -> TransitionCallbackReturn:
        """Ramp in (refused before the tare is done and after a trip)."""
        core = self.core
        if core.phase == 'taring':
            self._refuse(f'activate refused: the tare is not done '
                         f'({len(core._readings)}/{self.rig_config.tare_samples} samples); '
                         'is the load cell publishing?')
            return TransitionCallbackReturn.FAILURE
        if core.phase == 'tripped':
            self._refuse(f'activate refused: tripped ({core.trip.reason}); deactivate, clean '
                         'up and configure again')
            return TransitionCallbackReturn.FAILURE
        if self.state is None:
            self._refuse('activate refused: no actuator state received')
            return TransitionCallbackReturn.FAILURE
        core.activate(self.state[1])
        if self.task == 'frf':
            p = core.frf
            self.get_logger().info(
                f'frf task: {len(p.freqs)} frequencies {p.freqs[0]:g}-{p.freqs[-1]:g} Hz '
                f'about z0 = {p.z0 * 1e3:.1f} mm, once settled in contact there')
        self.get_logger().info(
            f'activating: segment {self.state[1] * 1e3:.1f} mm -> contact at '
            f'{core.contact_target * 1e3:.1f} mm at {self.rig_config.approach_velocity:g} m/s')
        self._phase_changed()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        """Ramp out to park (a tripped bridge is parking already)."""
        self._stop_loop()
        if self.core.phase != 'tripped':
            self.core.deactivate(self.core.command)
        self._phase_changed()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Forget the configuration (the actuator keeps its last, park, command)."""
        self.core = None
        self._phase_changed()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        """Park, then exit."""
        self._park_then_exit()
        return TransitionCallbackReturn.SUCCESS

    def wind_down(self) -> bool:
        """Return whether to go on after SIGINT or SIGTERM (run_node): park first.

        A stop request is a shutdown: the segment ramps out to park and the bridge exits
        once the measured state confirms it (exit 0; after a trip, the trip's code), or
        with EXIT_NOT_PARKED when it does not within the ramp's time and
        ``park_timeout``. Stopped at once, it left the segment pressing the pantograph
        wherever the signal came. A second signal ends it at once, the actuator where it
        is (``ros2 launch`` sends SIGTERM 5 s after SIGINT: a park from the loop, 2.6 s
        at the shipped 0.05 m/s, fits).
        """
        core = self.core
        now = time.monotonic()
        if self._stop_deadline is None:
            self._stop_deadline = now
            if core is None or core.phase == 'unconfigured':
                return False
            rig = self.rig_config
            travel = abs(core.command - rig.park) / min(rig.approach_velocity,
                                                        rig.park_velocity) + rig.hold_time
            # Lockstep runs on the rig's answers, slower than its time on a busy machine.
            pace = 1.0 if self.mode == 'realtime' else 5.0
            self._stop_deadline = now + pace * travel + rig.limits.park_timeout + 1.0
            self.get_logger().warning(
                f'stop requested in phase {core.phase}: parking first (within '
                f'{self._stop_deadline - now:.1f} s; a second Ctrl-C exits at once, the '
                'actuator where it is)')
            self._park_then_exit()
        if self.done:
            return False
        if now > self._stop_deadline:
            if core is not None and not core.parked_measured:
                self.exit_code = EXIT_NOT_PARKED
                self.get_logger().error(
                    'NOT PARKED at the stop: the measured state did not confirm the park in '
                    'time; the actuator position is UNKNOWN: secure the rig by hand')
            return False
        return True

    def _park_then_exit(self) -> None:
        self._stop_loop()
        if self.core is not None and self.core.phase not in ('tripped', 'inactive',
                                                             'taring', 'unconfigured'):
            self.core.deactivate(self.core.command)
        elif self.core is not None and self.core.phase in ('inactive', 'taring'):
            self.core.ending = True  # parked already: confirm it by measurement
        self._exit_after_park = True
        if self.core is None:
            self.done = True
        self._phase_changed()

    def on_error(self, state) -> TransitionCallbackReturn:
        """Park on any error in a transition."""
        if self.core is not None:
            self.core.trip_now(Trip('error', 'error in a lifecycle transition', self._t()),
                               self.core.command)
        return TransitionCallbackReturn.SUCCESS

    def _stop_loop(self) -> None:
        self._handshake = False
        self.loop_n = None

    # --- inputs -------------------------------------------------------------------------

    def _t(self) -> float:
        return self.cell[0] / 1e9 if self.cell else 0.0

    def _hw_clock(self, now: float) -> float:
        """Return the rig's time now: its newest stamp, run on by this node's clock since.

        The moves run on it: while samples flow they follow the rig's own ticks; when
        samples stop, this node's clock carries them on (a trip's park included).
        """
        best = None
        for sample, stamp in ((self.cell, 0), (self.state, 0)):
            if sample is not None:
                t = sample[stamp] / 1e9 + (now - sample[-1])
                best = t if best is None else max(best, t)
        return now if best is None else best

    def _ran(self, now: float) -> None:
        """Note that a callback of this node runs at ``now``.

        Nothing of this node ran for longer than the stale limit: it was stalled, and
        the samples that waited in its readers meanwhile are aged from now on, in
        whichever callback runs first. Left to the supervisor, a load-cell sample taken
        before it paired with the actuator state from before the stall and tripped
        stale (a 133 ms SIGSTOP on the approach: 'actuator state sample is 130.4 ms
        old', 1 of 2 runs).
        """
        if self.mode == 'realtime' and now - self._ran_at > self.rig_config.limits.stale_s:
            self._resumed_at = now
        self._ran_at = now

    def _on_cell(self, msg: WrenchStamped) -> None:
        self.activity += 1
        self.cell = (stamp_ns(msg.header.stamp), msg.wrench.force.z, time.monotonic())
        self._ran(self.cell[2])
        if self.mode == 'realtime':
            self._watch_bursts(self.cell[0], self.cell[2])
        if self.mode == 'realtime' or self._lockstep_complete():
            self._process()

    def _rig_time(self, now: float) -> float:
        """Return the rig's time now, to date a command sent now.

        A backlog taken after this node stalled is handled when it is taken, so its
        samples look fresh: the rig's clock, from the freshest samples (RigClock), says
        how old they are.
        """
        t = self._hw_clock(now)
        rig = self.rig_clock.now(now)
        return t if rig is None else max(t, rig)

    def _watch_bursts(self, stamp: int, arrived: float) -> None:
        """Note bursts: samples a period apart in rig time that come together, late.

        A burst is the hardware's only when this node was waiting meanwhile: its own
        CPU time over the gap was small (not busy) and its supervision ran during it (it
        was scheduled: no supervision gap beyond its period by half the lateness). (The
        EventsExecutor gives no DDS source timestamps.)
        """
        cpu = time.thread_time()
        self.rig_clock.sample(stamp / 1e9, arrived)
        prev, self._prev_cell = self._prev_cell, (stamp, arrived, cpu)
        if prev is None:
            return
        self._watch_silence(prev[0], stamp)
        wall = arrived - prev[1]
        if self._bunch and self.bursts[-1]['samples'] < self._bunch_max \
                and arrived - stamp / 1e9 - self._bunch_base > 0.5 * self.dt:
            # Still behind the offset before the burst: one of the samples sent with it.
            self.bursts[-1]['samples'] += 1
            if self.bursts[-1]['samples'] == 3:
                self._burst_reason()
            return
        self._bunch = 0
        # Late against the sample before, and against the freshest samples' offset (the
        # rig's clock): the sample before may itself have been taken late (the executor
        # busy with another callback), which hid a millisecond or more of a 5 ms burst
        # from the first measure (1 of 5 runs of bench_rig_faults' burst, 2026-12-24).
        late = wall - (stamp - prev[0]) / 1e9
        if self.rig_clock.offset is not None:
            late = max(late, self.rig_clock.offset - (stamp / 1e9 - arrived))
        if late < 4.0 * self.dt or self.core is None \
                or self.core.phase in ('unconfigured', 'taring'):
            return
        if cpu - prev[2] > 0.5 * wall or self._supervised_at < prev[1] + 0.25 * wall \
                or self._last_gap - SUPERVISE_S > 0.5 * late:
            # Busy, or not scheduled: this node's lateness, not the rig's. The supervisor
            # may run first when the node resumes (then its last gap is the stall: a
            # 62 ms one of the kernel's RT throttling was taken for a rig's burst).
            return
        self._bunch = 1
        self._bunch_base = prev[1] - prev[0] / 1e9  # arrival minus stamp before it
        self._bunch_max = int(round(late / self.dt)) + 1  # the held ones and this one
        self.core.follow.started = False  # the rig's commands were late: check afresh
        self.bursts.append({'samples': 1, 'length_ms': late * 1e3, 'phase': self.core.phase,
                            't_s': stamp / 1e9})

    def _watch_silence(self, prev: int, stamp: int) -> None:
        """Note a silence of the rig outside the loop: its stamps jump by more than 5 periods.

        In the loop the skipped line steps say it; before it (the approach, the settle) a
        rig whose driver stalled while its time ran on leaves only this gap, which the
        bridge rode holding its command (or the stale limit tripped).
        """
        core = self.core
        gap = (stamp - prev) / 1e9
        if gap <= BACKLOG_PERIODS * self.dt or core is None \
                or core.phase in ('unconfigured', 'running', 'tripped'):
            return
        self.silences.append({'t_s': stamp / 1e9, 'length_ms': gap * 1e3,
                              'phase': core.phase})
        worst = max(x['length_ms'] for x in self.silences)
        self._degrade(f'the rig sent no sample for {worst:.1f} ms at the longest, '
                      f'{len(self.silences)} time(s) outside the loop (its stamps jumped; '
                      f'first in the {self.silences[0]["phase"]}); ridden inside the envelope',
                      replaces='the rig sent no sample for')

    def _burst_reason(self) -> None:
        # Three samples or more held back and sent together: one late sample alone is a
        # rig that woke late, not a driver that held its samples.
        real = [b for b in self.bursts if b['samples'] >= 3]
        worst = max(b['length_ms'] for b in real)
        reason = (f'the rig sent its samples late and together {len(real)} '
                  f'time(s) (longest {worst:.1f} ms late); ridden inside the envelope')
        self._degrade(reason, replaces='the rig sent its samples late')

    def _stall_reason(self) -> None:
        """One degraded reason for every stall the bridge rode (replaced as they add up)."""
        st = self.stalls
        busy = sum(1 for x in st if x['cause'] == 'busy')
        text = (f'rig_bridge ran nothing for longer than the '
                f'{self.rig_config.limits.stale_s * 1e3:g} ms stale limit {len(st)} time(s) '
                f'(longest {max(x["length_ms"] for x in st):.1f} ms, in all '
                f'{sum(x["length_ms"] for x in st):.0f} ms; {busy} busy with its own '
                f'callbacks, {len(st) - busy} not scheduled); the rig held its last command '
                'meanwhile and stayed inside the envelope')
        self._degrade(text, replaces='rig_bridge ran nothing for longer')

    def _degrade(self, reason: str, replaces: str | None = None) -> None:
        """Add ``reason``; ``replaces``: the text of an earlier count of it, dropped."""
        if replaces is not None:
            self.degraded_reasons = [r for r in self.degraded_reasons if replaces not in r]
        if reason not in self.degraded_reasons:
            self.degraded_reasons.append(reason)
        self.get_logger().warning(f'degraded: {reason}', throttle_duration_sec=1.0)

    def _judge_models(self) -> dict | None:
        """Degrade the run when a watched model is off beyond its bound (physics/rig/watch.py).

        The watch's reasons replace their earlier wording (the amounts move as the fits
        go on); a reason stays once given, as the run's samples before it are suspect.
        """
        core = self.core
        if core is None or (core.actuator_watch.fits == 0 and not core.echo):
            return None
        rep = core.watch_report()
        before = list(self.degraded_reasons)
        for reason in rep['degraded_reasons']:
            # Its wording up to the first figure names it.
            self._degrade(reason, replaces=re.split(r'[-+\d]', reason, maxsplit=1)[0])
        if self.degraded_reasons != before:
            self._phase_changed(force=True)
        return rep

    def _lockstep_complete(self) -> bool:
        """Lockstep: whether every hardware stream has its sample of the cell's stamp."""
        key = self.cell[0] if self.cell is not None else None
        return (key is not None and self.state is not None and self.state[0] == key
                and (not self.accelerometer or (self.accel is not None
                                                and self.accel[0] == key)))

    def _on_imu(self, msg: Imu) -> None:
        self.activity += 1
        # The accelerometer reads specific force (REP 145): +g at rest.
        self.accel = (stamp_ns(msg.header.stamp), msg.linear_acceleration.z - G,
                      time.monotonic())
        if self.mode == 'lockstep' and self._lockstep_complete():
            self._process()

    def _state_columns(self, names) -> tuple:
        """Return the columns of the joint and of its command echo (None: no echo)."""
        if names != self._state_names:
            names = list(names)
            echo = names.index(self.echo_joint) if self.echo_joint in names else None
            self._state_cols = (names.index(self.joint) if names else 0, echo)
            self._state_names = names
        return self._state_cols

    def _on_state(self, msg: JointState) -> None:
        self.activity += 1
        try:
            i, e = self._state_columns(msg.name)
            z, v = msg.position[i], msg.velocity[i]
            u = msg.position[e] if e is not None else None
        except (ValueError, IndexError):
            self.bad_samples += 1
            self.get_logger().warning(f'rig/actuator/state without a {self.joint!r} position '
                                      'and velocity: ignored', throttle_duration_sec=1.0)
            return
        now = time.monotonic()
        self._ran(now)
        self.state = (stamp_ns(msg.header.stamp), float(z), float(v), now)
        self.states.append(self.state)
        if u is not None and self.core is not None:
            # The rig's echo of the command it applied: the watch's timing (BridgeCore).
            self.core.echoed(self.state[0] / 1e9, float(z), float(u))
        if self.mode == 'lockstep' and self._lockstep_complete():
            self._process()
        elif self.mode == 'realtime' and self.core is not None:
            # Following and the park are checked on every state, whatever the load cell does.
            was_tripped = self.core.phase == 'tripped'
            self.core.observe_state(self.state[0] / 1e9, float(z), float(v), now, now)
            if self.core.phase == 'tripped' and not was_tripped:
                self._on_trip()

    def _process(self) -> None:
        core = self.core
        if core is None or self.state is None or self.cell is None:
            return
        key = self.cell[0]
        if self.mode == 'lockstep':
            if key == self._processed:
                return
            self._processed = key
        self.samples += 1
        self._answered = True
        now = time.monotonic()
        core.clock = now
        state, ages, a = self._paired(key, now)
        was_tripped = core.phase == 'tripped'
        f = core.on_sample(key / 1e9, self.cell[1], state[1], state[2], a=a,
                           ages=ages, t_state=state[0] / 1e9, now=now)
        if core.phase == 'tripped' and not was_tripped:
            self._on_trip()
            return
        if core.frf_result is not None and not self._frf_noted:
            self._frf_done()
        if core.phase == 'frf' and self.mode == 'lockstep':
            # One command answers each sample (as the catenary's answers pace the loop),
            # so the test runs as fast as the hardware answers, deterministically.
            self._send(core.next_command())
        elif core.phase == 'ready' and core.repositioned:
            core.close_loop()
            self.loop_n = 0
            self._close_key = key
            self._wire_step = 0
            z, v = core.t0_wire
            self.get_logger().info(f'loop closed: segment on the t0 wire at {z * 1e3:.3f} mm')
            self._send(core.on_wire(z, v, 0, 0))
        elif core.phase == 'ready' and not self._handshake:
            self._handshake = True
            self._handshake_at = now
            f0 = core.t0_force
            self._force_sent = f0
            self._publish_force(0, f0)
            core.sent(0, f0)
            self.get_logger().info(f'at contact: t0 force {f0:.2f} N (mean over the settle '
                                   'time); starting the line')
        elif self.mode == 'realtime' and core.phase not in ('running', 'unconfigured'):
            self._command_outside_the_loop(key, now)
        elif core.phase == 'running' and self.loop_n is not None:
            if not self._loop_step(key, f):
                return
        self._phase_changed()

    def _paired(self, key: int, now: float):
        """Return the state for the load-cell sample ``key``, the samples' ages, the accel."""
        ages = None
        state = self.state
        if self.mode == 'realtime':
            # The state of this cell's stamp (or the newest before it): a backlog taken
            # after a stall pairs each reading with its own state, not the newest.
            for cand in reversed(self.states):
                if cand[0] <= key:
                    state = cand
                    break
            ages = {'load cell': now - max(self.cell[2], self._resumed_at),
                    'actuator state': now - max(self.state[3], self._resumed_at)}
        a = None
        if self.accelerometer and self.accel is not None:
            a = self.accel[1]
            if ages is not None:
                ages['accelerometer'] = now - self.accel[2]
        return state, ages, a

    def _command_outside_the_loop(self, key: int, now: float) -> None:
        core = self.core
        # Only commands outside the loop are dated by the rig's time (BridgeCore).
        core.rig_now = self._rig_time(now)
        if core.rig_now - key / 1e9 > BACKLOG_PERIODS * self.dt:
            # A sample of a backlog (this node stalled). The rig takes only the
            # newest command, and commands answering each old sample, a fraction of
            # a millisecond apart, would catch the move up at several times the
            # slew limits per rig period (seen: -448 m/s^2 after a 130 ms stall).
            # The timer commands meanwhile, one per period, on the rig's clock.
            self.backlog_samples += 1
        else:
            # One command per hardware sample, so a move advances with the rig's
            # own ticks (a free-running timer would jitter it and shake the panhead).
            u = core.next_command(self._hw_clock(now))
            if u is not None:
                self._send(u)

    def _loop_step(self, key: int, f: float) -> bool:
        """Send the line the force of the sample ``key``; False for a repeated sample."""
        core = self.core
        n = self.loop_n + 1
        if self.mode == 'realtime' and self._close_key is not None:
            # The line advances by the samples' stamps, not by their arrival.
            n = step_of(key - self._close_key, self.rate)
            if n <= self.loop_n:
                self.repeated_samples += 1
                return False
            for m in range(self.loop_n + 1, n):
                # Missed samples: the catenary holds the last force it had over them
                # (its _advance_to), and so does the shadow line.
                core.sent(m, self._force_sent)
            if n > self.loop_n + 1:
                self.skipped_steps += n - self.loop_n - 1
                self._degrade(f'{self.skipped_steps} line steps had no load-cell sample '
                              '(the hardware skipped them or they were lost)',
                              replaces='line steps had no load-cell sample')
        self.loop_n = n
        self.closed_steps = self.loop_n
        self._force_sent = f
        self._publish_force(self.loop_n, f)
        core.sent(self.loop_n, f)
        if self.n_steps is not None and self.loop_n >= self.n_steps:
            self.run_complete = True
            self._judge_models()
            if self.cfg.exit_when_parked:
                self._exit_after_park = True
            self._stop_loop()
            core.deactivate(core.command)
            self.get_logger().info(f'{self.n_steps} steps done: ramping out to park')
        return True

    def _frf_done(self) -> None:
        """Note the end of the stepped sine (the core ramps out); exit once parked."""
        self._frf_noted = True
        self.run_complete = True
        meas = self.core.frf_result
        self.get_logger().info(
            f'frf done: {meas.freqs.size} frequencies in {meas.duration:.1f} s, static '
            f'force {meas.static_force:.2f} N ({int(meas.settled.sum())} settled); '
            'ramping out to park')
        if self.cfg.exit_when_parked:
            self._exit_after_park = True

    def _on_wire(self, msg: JointState) -> None:
        self.activity += 1
        core = self.core
        if core is None:
            return
        core.clock = time.monotonic()
        try:
            i = list(msg.name).index(WIRE_JOINT) if msg.name else 0
            z, v = msg.position[i], msg.velocity[i]
        except (ValueError, IndexError):
            self.bad_samples += 1
            return
        t = stamp_ns(msg.header.stamp)
        if not (math.isfinite(z) and math.isfinite(v)):
            if core.phase != 'tripped':
                core.trip_now(Trip('nan_input', f'non-finite wire state ({z!r}, {v!r})',
                                   t / 1e9), core.command)
                self._on_trip()
            return
        if self._handshake and t == 0 and core.phase == 'ready':
            self._handshake = False
            if core.on_t0_wire(z, v):
                self.loop_n = 0
                self._close_key = self.cell[0] if self.cell is not None else None
                self._wire_step = 0
                self.get_logger().info(f'loop closed: wire at t0 {z * 1e3:.3f} mm')
                self._send(core.on_wire(z, v, 0, 0))
            else:
                self.get_logger().info(f'the line settled with the wire at {z * 1e3:.3f} mm: '
                                       'moving the segment there first')
            self._phase_changed()
        elif core.phase == 'running' and self.loop_n is not None:
            m = step_of(t, self.rate)
            # Lockstep: the answer to the newest force. Realtime: the newest answer,
            # which may lag the newest force by a sample or two.
            if self.mode == 'lockstep':
                if t == step_ns(self.loop_n, self.rate):
                    self._send(core.on_wire(z, v, m, m))
                return
            # Only the newest waiting answer is worth a command: behind (a stall, a
            # busy bridge), one compensation instead of one per queued answer lets the
            # bridge catch up rather than fall further behind.
            newer = []
            take_all(self.sub_wire, lambda w, _info: newer.append(w), WIRE_DRAIN)
            for w in reversed(newer):
                try:
                    j = list(w.name).index(WIRE_JOINT) if w.name else 0
                    wz, wv = w.position[j], w.velocity[j]
                except (ValueError, IndexError):
                    self.bad_samples += 1
                    continue
                wm = step_of(stamp_ns(w.header.stamp), self.rate)
                if math.isfinite(wz) and math.isfinite(wv) and wm <= self.loop_n:
                    self.superseded_wires += 1 + newer.index(w)
                    z, v, m = wz, wv, wm
                    break
            if self._wire_step < m <= self.loop_n:
                self._wire_step = m
                # The rig's time as this command leaves, for the watch (BridgeCore).
                core.rig_now = self._rig_time(time.monotonic())
                self._send(core.on_wire(z, v, m, self.loop_n))

    def _on_estop(self, request, response):
        self.activity += 1
        core = self.core
        if core is None:
            response.success = False
            response.message = 'rig_bridge is unconfigured: it commands nothing'
            return response
        if core.phase != 'tripped':
            core.trip_now(Trip('estop', 'e-stop requested on rig/estop', self._t()),
                          core.command)
            self._on_trip()
        response.success = True
        response.message = f'tripped: {core.trip.reason}; holding, then parking'
        return response

    # --- outputs ------------------------------------------------------------------------

    def _send(self, u: float, timer: bool = False) -> None:
        core = self.core
        if core is not None and core.command_velocity is not None:
            # A position-velocity interface: the point and its velocity (the shaped rate).
            self._msg_cmd.data = [float(u), float(core.command_velocity)]
        else:
            self._msg_cmd.data = [float(u)]
        self._answered = False
        self._last_cmd_at = time.monotonic()
        if not timer:
            self._sample_cmd_at = self._last_cmd_at
        self.pub_cmd.publish(self._msg_cmd)

    def _publish_force(self, n: int, f: float) -> None:
        msg = self._msg_force
        msg.header.stamp = to_stamp(step_ns(n, self.rate))
        msg.wrench.force.z = float(f)
        self.pub_force.publish(msg)

    def _on_trip(self) -> None:
        core = self.core
        self._stop_loop()
        # A trip that follows a stall of this node may be the stall's doing (a command
        # that reached the rig late reads as an actuator that did not follow): say so.
        now = time.monotonic()
        recent = max((g for at, g in self._gaps if now - at <= 1.0), default=0.0)
        core.trip = trip = dataclasses.replace(core.trip, context={
            **(core.trip.context or {}), 'bridge_longest_gap_1s_ms': recent * 1e3})
        info = trip.as_dict()
        info['wall_time'] = time.time()
        self.trips.append(info)
        rig = self.rig_config
        self.get_logger().error(
            f'TRIP {trip.code}: {trip.reason} (t={trip.t:.3f} s); holding '
            f'{rig.hold_time:g} s, then parking at {rig.park * 1e3:.0f} mm at '
            f'{rig.park_velocity:g} m/s')
        if recent > 4.0 * SUPERVISE_S:
            self.get_logger().error(
                f'rig_bridge itself ran nothing for {recent * 1e3:.0f} ms within the second '
                'before this trip: its commands may have reached the rig that late')
        self._phase_changed(force=True)
        self._publish_diagnostics()

    def _lifecycle_label(self) -> str:
        try:
            return self._state_machine.current_state[1]
        except Exception:  # noqa: BLE001 - the state machine is gone at destruction
            return 'unknown'

    def _actuator(self) -> str:
        """Where the actuator is, as measured: parked, unknown (park not confirmed), ..."""
        core = self.core
        if core is None:
            return 'not commanded'
        if core.park_failed:
            return 'unknown'
        if core.parked_measured:
            return 'parked'
        if core.ending:
            return 'parking'
        return 'commanded'

    def _status_dict(self, message: str = '') -> dict:
        core = self.core
        return {'lifecycle': self._lifecycle_label(),
                'parked': (core.parked_measured if core and core.ending else None),
                'actuator': self._actuator(),
                'degraded': list(self.degraded_reasons),
                'phase': core.phase if core else 'unconfigured',
                'trip': core.trip.as_dict() if core and core.trip else None,
                'tare_n': core.estimator.tare if core and core.phase != 'taring' else None,
                'command_m': core.command if core else None,
                'loop_step': self.loop_n, 'message': message, 'wall_time': time.time()}

    def _publish_status(self, message: str = '') -> None:
        from panto_ros.nodes.common import clean_json
        self.pub_status.publish(String(data=json.dumps(clean_json(self._status_dict(message)),
                                                       sort_keys=True)))

    def _phase_changed(self, force: bool = False) -> None:
        phase = (self.core.phase if self.core else 'unconfigured', self._lifecycle_label())
        if force or phase != self._last_phase:
            self._last_phase = phase
            self._publish_status(f'phase {phase[0]}')

    # --- timers -------------------------------------------------------------------------

    def _tick(self) -> None:
        """Command the ramps and holds, one command per sample period."""
        core = self.core
        if core is None or core.phase in ('running', 'unconfigured', 'frf') or self._handshake:
            # The frf's commands answer its samples (_process): blind, it holds, as the
            # approach does, and the stale limit judges.
            return
        now = time.monotonic()
        core.clock = now
        core.rig_now = self._rig_time(now)
        if self.mode == 'realtime' and now - self._sample_cmd_at < 5.0 * self.dt:
            # Each sample commands the next (see _process); this timer commands only
            # once samples stop: the moves and a trip's park go on whatever the hardware
            # sends (a rig takes the newest command, so a double one does no harm).
            return
        if self.mode == 'lockstep' and not self._answered and self.samples > 0:
            return
        if self.mode == 'realtime' and core.phase == 'approach':
            # Toward the pantograph only on fresh samples: blind, the approach holds (the
            # hardware keeps its last command) and the stale limit judges. Carried on, a
            # rig that stalled 334 ms woke to a command 16 mm further down and tripped
            # on velocity at its actuator's limit. A park moves away: it goes on.
            return
        u = core.next_command(self._hw_clock(now))
        if u is not None:
            self._send(u, timer=True)
        self._phase_changed()

    def _supervise(self) -> None:
        """Stalls, stale samples, the park's confirmation, autostart, the end of a run."""
        core = self.core
        now = time.monotonic()
        # How long this node ran nothing (a stalled PC, not stale hardware): the
        # supervisor is due every SUPERVISE_S.
        gap = now - self._supervised_at
        self._supervised_at = now
        self._ran(now)
        self.gc.collect()
        self._last_gap = gap
        self._gaps.append((now, gap))
        cpu = time.thread_time()
        busy, self._cpu_at = cpu - self._cpu_at, cpu
        phase = core.phase if core is not None else 'unconfigured'
        if gap > self.max_gaps.get(phase, 0.0):
            self.max_gaps[phase] = gap
        if self._autostart:
            self._drive_autostart()
        if core is None:
            return
        limit = self.rig_config.limits.stale_s
        moving = phase in ('approach', 'settle', 'ready', 'running', 'frf', 'ramp_out',
                           'tripped')
        if gap > limit and self.mode == 'realtime':
            # The samples that came meanwhile wait in the reader: age them from now on.
            self._resumed_at = now
            # Commands sent late reach the rig later than the actuator model assumes:
            # start the following check again from the measured segment.
            core.follow.started = False
            if moving:
                # Its own CPU time tells a bridge that could not keep up (its callbacks
                # took the time) from one this computer did not run.
                cause = ('rig_bridge was busy (its own callbacks took '
                         f"{busy * 1e3:.0f} ms of CPU: it cannot keep up with the rig's "
                         'rate)') if busy > 0.5 * gap else 'this computer did not run rig_bridge'
                self.stalls.append({'length_ms': gap * 1e3, 'cpu_ms': busy * 1e3,
                                    'phase': phase, 'at_s': now - self._created,
                                    'cause': 'busy' if busy > 0.5 * gap else 'not scheduled'})
                if gap > self.rig_config.limits.bridge_stall and phase != 'tripped':
                    core.trip_now(Trip(
                        'bridge_stall', f'rig_bridge ran no supervision for {gap * 1e3:.0f} '
                        f'ms (limit {self.rig_config.limits.bridge_stall * 1e3:.0f} ms), so '
                        f'the rig held a stale command all that time: {cause}', self._t(),
                        gap, self.rig_config.limits.bridge_stall), core.command)
                    self._on_trip()
                else:
                    self._stall_reason()
        if core.phase not in ('tripped', 'unconfigured'):
            stale = None
            if self.mode == 'realtime' and self.cell is not None and self.state is not None:
                # A transition callback that held the executor (configure loads the
                # config), or a stall of this process, delays every sample behind it:
                # age them from its end.
                since = max(self._transition_at, self._resumed_at)
                streams = [('load cell', self.cell[2]), ('actuator state', self.state[3])]
                if self.accelerometer:
                    # Never arrived counts from the start of the supervision.
                    streams.append(('accelerometer', self.accel[2] if self.accel is not None
                                    else self._created))
                for name, arrived in streams:
                    age = now - max(arrived, since)
                    if age > self.max_ages.get(name, 0.0):
                        self.max_ages[name] = age
                    if age > limit:
                        stale = (name, now - arrived, limit)
                        break
            elif self.mode == 'lockstep' and not self._answered and not self._handshake:
                timeout = self.cfg.lockstep_timeout_s
                if now - self._last_cmd_at > timeout:
                    stale = ('hardware answer', now - self._last_cmd_at, timeout)
            if stale is not None:
                name, age, lim = stale
                core.trip_now(Trip('stale', f'{name} sample is {age * 1e3:.1f} ms old (limit '
                                   f'{lim * 1e3:.1f} ms)', self._t(), age, lim),
                              core.command)
                self._on_trip()
        self._supervise_park(now)

    def _supervise_park(self, now: float) -> None:
        """Confirm the park by measurement; read the load cell's drift; decide the exit."""
        core = self.core
        core.supervise(now)
        rig = self.rig_config
        if core.park_failed and not self._park_logged:
            self._park_logged = True
            z = core.park_check.last_z
            where = 'no actuator state arrived' if z is None or (
                self.state is not None and now - self.state[3] > rig.limits.stale_s) \
                else f'the last measured segment was at {z * 1e3:.1f} mm'
            self.get_logger().error(
                f'NOT PARKED: the command reached park ({rig.park * 1e3:.0f} mm) but the '
                f'measured state did not confirm it within {rig.limits.park_timeout:g} s '
                f'({where}); the actuator position is UNKNOWN: secure the rig by hand')
            self._phase_changed(force=True)
            self._publish_diagnostics()
        if core.parked_measured and self._confirmed_at is None:
            self._confirmed_at = now
            z, _ = core.park_check.confirmed
            self.get_logger().info(f'parked: measured at {z * 1e3:.1f} mm; reading the load '
                                   'cell again for its drift')
            self._phase_changed(force=True)
        if core.parked_measured and core.offset_drift is None and core.drift_done is False:
            # The load cell must be read again at park; a silent one cannot be.
            wait = 2.0 * rig.tare_samples * self.dt + 0.5
            if now - self._confirmed_at > wait and self._drift_note is None:
                self._drift_note = (f'the load cell gave no {rig.tare_samples} readings at '
                                    f'park within {wait:g} s: its drift is unknown')
                self._degrade(self._drift_note)
        if core.offset_drift is not None and self._drift_note is None:
            drift = core.offset_drift
            ref = max(core.t0_force, rig.limits.contact_min)
            allowed = rig.limits.offset_drift * ref
            self._drift_note = (f'load-cell offset drift at park {drift:+.2f} N '
                                f'({drift / ref * 100:+.1f} % of the {ref:.1f} N t0 force; '
                                f'allowed {allowed:.2f} N)')
            if abs(drift) > allowed and core.t0_force > 0:
                self._degrade(self._drift_note + ': every force of the run is suspect by '
                              'up to that amount')
            else:
                self.get_logger().info(self._drift_note)
        settled = core.parked_measured and (core.drift_done or self._drift_note is not None)
        ending = (core.phase == 'tripped' and self.cfg.exit_on_trip) or (
            self._exit_after_park and core.phase in ('inactive', 'tripped'))
        if not ending or not core.parked:
            return
        if core.park_failed:
            self.exit_code = EXIT_NOT_PARKED
            self.done = True
        elif settled:
            self.exit_code = EXIT_TRIPPED if core.phase == 'tripped' else 0
            self.done = True

    def _drive_autostart(self) -> None:
        label = self._lifecycle_label()
        hardware = (self.cell is not None and self.state is not None and (
            not self.accelerometer or self.accel is not None)) if self.mode == 'realtime' \
            else self.pub_cmd.get_subscription_count() >= 1
        ready = hardware and conditions_met(self, self.conditions,
                                            [self.pub_force, self.pub_status])
        if self._autostart == 'configure' and label == 'unconfigured' and ready:
            # Configure (and tare) once the whole loop is up: the other processes'
            # start-up (imports, model builds) would otherwise compete with the tare.
            self.trigger_configure()
            self._transition_at = time.monotonic()
            self._autostart = 'activate'
            if self._lifecycle_label() == 'unconfigured':
                # Autostart has nobody to fix the config: end with the reason (logged).
                self.exit_code = EXIT_CONFIG
                self.done = True
        elif self._autostart == 'activate' and self.core is not None and \
                self.core.phase == 'inactive' and ready:
            self.trigger_activate()
            self._transition_at = time.monotonic()
            self._autostart = None
        elif self._autostart == 'configure' and time.monotonic() - self._created > 10.0:
            if self.mode == 'realtime':
                missing = [self.resolve_topic_name(name) for name, got in (
                    ('rig/load_cell', self.cell), ('rig/actuator/state', self.state),
                    ('rig/segment/imu', self.accel if self.accelerometer else True))
                    if got is None]
            else:
                missing = [] if self.pub_cmd.get_subscription_count() else [
                    'a subscriber of ' + self.resolve_topic_name('rig/actuator/command')]
            what = ('no samples yet on ' + ', '.join(missing)) if missing else \
                f'the wait_for conditions {self.cfg.wait_for} do not hold'
            self.get_logger().warning(f'autostart: waiting for the rig hardware: {what}',
                                      throttle_duration_sec=5.0)

    def _publish_diagnostics(self) -> None:
        core = self.core
        if core is None:
            level, text = WARN, 'unconfigured'
        elif core.park_failed:
            level, text = ERROR, ('NOT PARKED: actuator position unknown'
                                  + (f'; TRIPPED ({core.trip.code}): {core.trip.reason}'
                                     if core.trip else ''))
        elif core.phase == 'tripped':
            level, text = ERROR, f'TRIPPED ({core.trip.code}): {core.trip.reason}'
        elif core.phase in ('running',):
            level, text = OK, f'running, line step {self.loop_n}'
        elif core.phase == 'frf' and core.sine is not None:
            sine = core.sine
            step = max(sine._k, -1)
            level, text = OK, ('frf: static force at z0' if step < 0 else
                               f'frf: step {step + 1} of {len(core.frf.freqs)}, '
                               f'{core.frf.freqs[step]:.3g} Hz')
        else:
            level, text = OK, core.phase
        values = dict(self.rig_config.limits_dict())
        values.update({'phase': core.phase if core else 'unconfigured',
                       'lifecycle': self._lifecycle_label(), 'samples': self.samples,
                       'bad_samples': self.bad_samples, 'trips': len(self.trips),
                       'actuator': self._actuator(), 'stalls': len(self.stalls),
                       'bursts': len(self.bursts), 'skipped_steps': self.skipped_steps})
        if core is not None:
            values['tare_n'] = core.estimator.tare
            values['command_m'] = core.command
            values['force_n'] = core.force
            values['follow_error_m'] = core.follow.error
            values['shaped_commands'] = core.shaper.limited
            rep = self._judge_models()
            if rep is not None:
                act, pan = rep['actuator'], rep['pantograph']
                values.update({'actuator_delay_ms': act['delay_ms'],
                               'actuator_delay_configured_ms': act['configured_delay_ms'],
                               'actuator_natural_hz': act['natural_hz'],
                               'actuator_natural_configured_hz': act['configured_natural_hz'],
                               'actuator_model_rms_error_mm': act['rms_error_mm'],
                               'actuator_fits': act['fits'],
                               'command_timing': act['command_timing']})
                lat = rep['command_latency']
                if lat is not None:
                    # From the rig's command echo: how late the loop's commands acted.
                    values.update({'command_late_fraction': lat['late_fraction'],
                                   'command_latency_p50_ms': lat['p50_ms'],
                                   'command_latency_p99_ms': lat['p99_ms'],
                                   'command_latency_max_ms': lat['max_ms'],
                                   'commands_superseded': lat['superseded']})
                if pan is not None:
                    values.update({'pantograph_model_rms_error_n': pan['rms_error_n'],
                                   'pantograph_model_relative_error': pan['relative_error']})
                if rep['degraded_reasons'] and level == OK:
                    level = WARN
                    text += '; degraded: ' + '; '.join(rep['degraded_reasons'])
            if core.trip is not None:
                values['trip_code'] = core.trip.code
                values['trip_reason'] = core.trip.reason
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'envelope'), level, text, values,
                             hardware_id=self.rig_config.name)]
        self.pub_diag.publish(msg)

    def report(self) -> dict:
        """Return what the run did: phase, trips, tare, counts, limits."""
        core = self.core
        watch = core.watch_report() if core else None
        return {'rig': self.rig_config.name, 'mode': self.mode, 'task': self.task,
                'frf': self._frf_report(),
                'phase': core.phase if core else 'unconfigured',
                'lifecycle': self._lifecycle_label(),
                'tripped': bool(self.trips), 'trips': self.trips,
                'tare_n': core.estimator.tare if core else None,
                'loop_steps': self.closed_steps, 'run_complete': self.run_complete,
                'samples': self.samples, 'bad_samples': self.bad_samples,
                'refused_transitions': self.refusals,
                'max_sample_age_ms': {k: v * 1e3 for k, v in self.max_ages.items()},
                'max_supervise_gap_ms': {k: v * 1e3 for k, v in self.max_gaps.items()},
                'limits': self.rig_config.limits_dict(), 'exit_code': self.exit_code,
                'parked': bool(core and core.parked_measured),
                'actuator': self._actuator(),
                'park_measured_m': (core.park_check.confirmed[0]
                                    if core and core.parked_measured else None),
                'last_measured_m': core.park_check.last_z if core else None,
                'refusal': core.refusal if core else None,
                'follow_fault': core.follow_fault if core else None,
                'follow_max_error_mm': core.follow.max_error * 1e3 if core else None,
                'approach': ({'stiffness_n_per_m': core.approach_check.stiffness,
                              'contact_descent_m': core.approach_check.contact_descent,
                              'min_force_n': (core.approach_check.min_force
                                              if math.isfinite(core.approach_check.min_force)
                                              else None)} if core else None),
                't0_force_n': core.t0_force if core else None,
                'offset_drift_n': core.offset_drift if core else None,
                'offset_drift': self._drift_note,
                'shaped_commands': core.shaper.limited if core else 0,
                'stalls': self.stalls, 'bursts': self.bursts, 'silences': self.silences,
                'backlog_samples': self.backlog_samples,
                'skipped_steps': self.skipped_steps,
                'repeated_samples': self.repeated_samples,
                'superseded_wires': self.superseded_wires,
                'gc_pauses': {f'gen{g}': {'count': c, 'longest_ms': m * 1e3}
                              for g, (c, m) in self.gc_pauses.items()},
                'gc_collector': self.gc.as_dict(),
                'model_watch': watch,
                'command_latency': watch['command_latency'] if watch else None,
                'degraded': bool(self.degraded_reasons),
                'degraded_reasons': list(self.degraded_reasons)}

    def _frf_sound(self) -> str | None:
        """Return why the frf measurement must not be written, or None when it may be."""
        core = self.core
        if core is None:
            return 'rig_bridge was not configured (no tare, no test)'
        if core.frf is None:
            return 'not the frf task'
        if core.trip is not None:
            return f'tripped ({core.trip.code}): {core.trip.reason}'
        if core.frf_result is None:
            return f'the stepped sine did not finish (phase {core.phase})'
        if not core.parked_measured:
            return ('the park was not confirmed by the measured state' if core.park_failed
                    else 'the segment was not parked (measured) yet')
        return None

    def _frf_report(self) -> dict | None:
        """Return the frf task's part of the report (None in the loop task)."""
        core = self.core
        if self.task != 'frf':
            return None
        why = self._frf_sound()
        out = {'complete': why is None, 'not_written_because': why,
               'path': self.cfg.frf_path or None, 'written': self._frf_written}
        meas = core.frf_result if core is not None else None
        if meas is not None:
            out.update({'frequencies_hz': [float(f) for f in meas.freqs],
                        'settled': [bool(x) for x in meas.settled],
                        'static_force_n': meas.static_force, 'duration_s': meas.duration,
                        'samples': meas.samples})
        elif core is not None and core.sine is not None:
            out['steps_measured'] = len(core.sine._out)
        return out

    def _write_frf(self) -> None:
        """Write the measurement when the test is sound; else say why there is none."""
        why = self._frf_sound()
        path = self.cfg.frf_path
        if why is not None:
            self.get_logger().error(f'frf: no measurement written: {why}')
            return
        if not path:
            return
        from panto_ros.config import write_frf_measurement
        meas = self.core.frf_result
        meas.info.update({'rig': self.rig_config.name, 'path': f'rig_bridge, frf task, '
                          f'{self.mode}', 'degraded_reasons': list(self.degraded_reasons),
                          'park_measured_m': self.core.park_check.confirmed[0],
                          'offset_drift_n': self.core.offset_drift})
        try:
            write_frf_measurement(path, meas.as_dict())
        except OSError as exc:
            self.get_logger().error(f'frf: cannot write {path}: {exc}')
            return
        self._frf_written = True
        self.get_logger().info(f'frf: wrote {path}')

    def finish(self, interrupted: bool) -> None:
        """Publish the last status and diagnostics; write the report."""
        if self.task == 'frf':
            self._write_frf()
        self._judge_models()
        self._publish_status('exiting')
        self._publish_diagnostics()
        rep = self.report()
        rep['interrupted'] = interrupted
        if self.trips:
            self.get_logger().error(f'run ended TRIPPED: {self.trips[0]["reason"]}')
        if self.core is not None and self.core.park_failed:
            self.get_logger().error('run ended NOT PARKED: the actuator position is unknown')
        elif self.degraded_reasons:
            self.get_logger().warning('run degraded: ' + '; '.join(self.degraded_reasons))
        path = self.cfg.report_path
        if path:
            write_json(path, rep)


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros rig_bridge``."""
    return run_node(RigBridge, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
