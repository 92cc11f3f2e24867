"""catenary: the contact line and the train, closing the loop around the pantograph.

Runs the configured catenary model as ``CatenarySide`` of panto_ros.physics.simulation,
the object the batch simulator uses. Subscribes ``contact_force``; publishes
``wire/excitation``, ``train/odometry``, ``line/geometry`` and ``line/markers`` (latched)
and ``/diagnostics``. The line is driven by the force samples' stamps, never by its own
clock, so it is the same node in both modes; several pantographs have their streams under
``pantograph_i/``. Topics, messages and QoS: docs/hil_protocol.md (how the node answers
each sample: "The catenary node"); parameters: ``params.CATENARY``.
"""

from __future__ import annotations

from collections import deque
import dataclasses
from dataclasses import dataclass, field
import gc
import json
import math
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from panto_ros.config import load_catenary
from panto_ros.nodes.common import (
    DIAGNOSTICS_QOS,
    ERROR,
    LATCHED_QOS,
    OK,
    WARN,
    WIRE_JOINT,
    WIRE_SLOT_JOINTS,
    GraphWatch,
    PantoNode,
    ReaderLoss,
    conditions_met,
    every,
    loop_reader_qos,
    lost_events,
    parse_wait_for,
    run_node,
    stamp_ns,
    status,
    status_name,
    step_ns,
    step_of,
    stream_qos,
    take_pending,
    write_report,
)
from panto_ros.nodes.loops import RING, SlackCollector, _recent, percentiles_us
from panto_ros.nodes.params import CATENARY, declare, deviation_of, on_set, parse_overrides
from panto_ros.nodes.raw import Writer, decode_or_deserialize, header_stamp, wrench_force
from panto_ros.physics.catenary.base import geometry_around
from panto_ros.physics.simulation import CatenarySide

#: Samples kept for the per-stage cost (LineStats.stages): the last 65 s at 1 kHz.
STAGE_RING = 1 << 16

#: Poll the contact_force reader when no sample came for this long (s, wall).
POLL_IDLE_S = 0.04
#: Samples behind the percentiles in /diagnostics (the report at exit uses them all): a
#: percentile over the whole ring, in the thread that answers the samples, grows with
#: the run (up to 2^20 samples).
DIAG_SAMPLES = 2000


#: Samples of one pantograph kept for steps the line has not reached (several
#: pantographs: the line steps once all of them are in). A pantograph further ahead than
#: this (another one silent for as long) has its oldest kept sample taken as its force
#: at the line's step.
AHEAD_MAX = 256


#: Metres of an endless line shown by ``line/markers`` from the start position.
MARKERS_AHEAD = 1000.0


# What the Writers write and the force decoder reads (nodes.raw).
def _put_wire(msg, values) -> None:
    msg.position[0], msg.velocity[0], msg.effort[0] = values


def _put_wires(msg, values) -> None:
    # (z, v, f) of the lower wire, then (z, v, f) of each wire slot.
    n = len(msg.position)
    for i in range(n):
        msg.position[i], msg.velocity[i], msg.effort[i] = values[3 * i:3 * i + 3]


def _put_odometry(msg, values) -> None:
    msg.pose.pose.position.x, msg.twist.twist.linear.x = values


def _force_of_msg(msg: WrenchStamped) -> tuple[int, float]:
    return stamp_ns(msg.header.stamp), msg.wrench.force.z


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def geometry_json(line: CatenarySide, rate_hz: float, run_id: str = '') -> dict:
    """Return the static line description published on ``line/geometry``.

    An endless line gives its repeating section once (``endless``, ``period``); infinite
    values (its length, the open end of its evaluation window) are null, so the JSON
    stays standard.
    """
    geo = line.catenary.geometry()
    supports = [float(s) for s in geo.supports]
    spans = [b - a for a, b in zip(supports, supports[1:]) if b > a]
    window = line.catenary.evaluation_window()
    return {
        'catenary': line.catenary.name, 'length': _finite(line.catenary.length),
        'endless': geo.period is not None,
        'period': float(geo.period) if geo.period is not None else None,
        'nominal_height': float(geo.nominal_height),
        'span': float(sorted(spans)[len(spans) // 2]) if spans else None,
        'supports': supports, 'droppers': [float(d) for d in geo.droppers],
        'sections': [dict(s) for s in geo.sections],
        'overlaps': [dict(o) for o in geo.overlaps],
        'evaluation_window': [_finite(w) for w in window] if window else None,
        'speed': line.speed, 'start_position': line.x0, 'rate_hz': rate_hz,
        'run_id': run_id,
    }


def markers(geo: dict, frame_id: str, line: CatenarySide | None = None) -> MarkerArray:
    """Supports and droppers as RViz markers (x along the track, z up, metres).

    An endless line shows its section tiled over ``MARKERS_AHEAD`` from the start.
    """
    out = MarkerArray()
    h = geo['nominal_height']
    if geo.get('endless') and line is not None:
        near = geometry_around(line.catenary.geometry(), line.x0, 0.0, MARKERS_AHEAD)
        geo = dict(geo, supports=near.supports, droppers=near.droppers)
    for i, (ns, xs, size, color) in enumerate((
            ('supports', geo['supports'], 0.3, (0.8, 0.2, 0.2)),
            ('droppers', geo['droppers'], 0.1, (0.2, 0.6, 0.9)))):
        m = Marker()
        m.header.frame_id = frame_id
        m.ns = ns
        m.id = i
        m.type = Marker.CUBE_LIST
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = size
        m.color.r, m.color.g, m.color.b = color
        m.color.a = 1.0
        from geometry_msgs.msg import Point
        m.points = [Point(x=float(x), y=0.0, z=float(h)) for x in xs]
        out.markers.append(m)
    return out


@dataclass
class LineStats:
    """What the line node counts (reported in /diagnostics)."""

    samples: int = 0  # forces that advanced the line
    duplicates: int = 0  # re-sent stamps answered again
    old: int = 0  # stamps older than the line's step, ignored
    gaps: int = 0  # steps bridged over lost samples
    bad: int = 0  # non-finite forces refused
    unreadable: int = 0  # samples that are not a WrenchStamped in CDR, refused
    end_refused: int = 0  # steps past the end of the line refused
    restarts: int = 0  # t0 samples after the start
    polled: int = 0  # samples taken by the idle poll, not by the executor
    costs: int = 0  # samples timed
    cost: np.ndarray = field(default_factory=lambda: np.full(RING, 0, dtype=np.int64))
    gc_runs: int = 0  # realtime: collections run right after an answer
    gc_max_ns: int = 0

    physics_n: int = 0  # line advances timed
    physics: np.ndarray = field(default_factory=lambda: np.full(RING, 0, dtype=np.int64))
    #: The same steps in this thread's CPU time: wall minus CPU is time the thread
    #: waited for a core (preempted, or the machine stalled), not the model's cost.
    physics_cpu: np.ndarray = field(default_factory=lambda: np.full(RING, 0, dtype=np.int64))

    #: The next step's force-free part, solved once the answer is out (predict_ahead):
    #: off the loop's path, but in the tick's time.
    ahead_n: int = 0
    ahead: np.ndarray = field(default_factory=lambda: np.full(RING, 0, dtype=np.int64))
    ahead_cpu: np.ndarray = field(default_factory=lambda: np.full(RING, 0, dtype=np.int64))

    #: Where a sample's cost goes (one contact point), over the last STAGE_RING samples:
    #: callback entry -> line step starts (decode, checks, bookkeeping), line step ->
    #: wire state published, wire state -> odometry published and the answer timed.
    stages_n: int = 0
    stages: np.ndarray = field(default_factory=lambda: np.full((STAGE_RING, 3), 0, np.int64))

    def stages_us(self) -> dict:
        """Percentiles of each stage of :attr:`stages` (us), by name."""
        s = self.stages[:min(self.stages_n, STAGE_RING)]
        return {name: percentiles_us(s[:, k])
                for k, name in enumerate(('before_step', 'wire_out', 'odometry_out'))}

    def cost_us(self, last: int | None = None) -> dict:
        """Percentiles of a sample's cost, callback entry -> answers published (us)."""
        return percentiles_us(_recent(self.cost, self.costs, last))

    def physics_done(self, ns: int, cpu_ns: int) -> None:
        """Note the wall and thread-CPU time the line's own step(s) for one sample took."""
        self.physics[self.physics_n % RING] = ns
        self.physics_cpu[self.physics_n % RING] = cpu_ns
        self.physics_n += 1

    def ahead_done(self, ns: int, cpu_ns: int) -> None:
        """Note the wall and thread-CPU time of a next step's part solved ahead."""
        self.ahead[self.ahead_n % RING] = ns
        self.ahead_cpu[self.ahead_n % RING] = cpu_ns
        self.ahead_n += 1

    def ahead_us(self) -> dict:
        """Percentiles of the part of the next step solved ahead (us), wall time."""
        return percentiles_us(self.ahead[:min(self.ahead_n, RING)])

    def ahead_cpu_us(self) -> dict:
        """Percentiles of the part of the next step solved ahead (us), thread CPU time."""
        return percentiles_us(self.ahead_cpu[:min(self.ahead_n, RING)])

    def physics_us(self) -> dict:
        """Percentiles of the line model's step alone (us), without the DDS work."""
        return percentiles_us(self.physics[:min(self.physics_n, RING)])

    def physics_cpu_us(self) -> dict:
        """Percentiles of the line model's step alone in thread CPU time (us)."""
        return percentiles_us(self.physics_cpu[:min(self.physics_n, RING)])
    foreign: int = 0  # t0 samples refused while a foreign contact_force publisher is on
    #: The most steps a sample came behind the wall clock since t0: about the samples
    #: waiting in the reader then (its backlog; a callback cannot see it otherwise).
    max_lag: int = 0


class CatenaryNode(PantoNode):
    """The configured line under a train at constant speed."""

    def __init__(self):
        super().__init__('catenary')
        self.cfg = cfg = declare(self, CATENARY)
        catenary = load_catenary(cfg.catenary, parse_overrides(cfg.line_overrides) or None,
                                 **deviation_of(cfg))
        #: A line with overlaps: wire/excitation carries each wire; the contact force
        #: received is their sum, split again by the wires sent (CatenarySide.advance_split).
        self.wired = getattr(catenary, 'wire_slots', 1) > 1
        if self.wired and cfg.pantographs > 1:
            raise ValueError(f'{cfg.catenary}: a line with overlaps (two contact wires) takes '
                             'one pantograph')
        if cfg.start_position >= catenary.length:
            raise ValueError(f'start_position {cfg.start_position:g} m is beyond the end of '
                             f'the line ({catenary.length:g} m)')
        self.n_p = cfg.pantographs
        offsets = [-i * cfg.spacing for i in range(self.n_p)] if self.n_p > 1 else None
        if offsets and cfg.start_position + offsets[-1] < 0:
            raise ValueError(f'pantograph {self.n_p} would start at '
                             f'{cfg.start_position + offsets[-1]:g} m, before the line '
                             f'starts (start_position {cfg.start_position:g} m, spacing '
                             f'{cfg.spacing:g} m)')
        self.line = CatenarySide(catenary, cfg.speed_kmh / 3.6, 1.0 / cfg.rate_hz,
                                 cfg.start_position, offsets, cfg.speed_ramp_m)
        self.conditions = parse_wait_for(cfg.wait_for)
        if cfg.realtime_priority > 0:
            try:  # the executor thread, which serves every contact_force sample
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.realtime_priority))
            except (OSError, AttributeError) as exc:
                self.get_logger().warning(f'SCHED_FIFO {cfg.realtime_priority} refused ({exc})')
        self.stats = LineStats()
        self.started = False
        self.pending = None  # the t0 sample held until the start conditions hold
        self.force = float('nan')
        self.last_sample_wall = None
        self.collector = SlackCollector(self.stats) if cfg.mode == 'realtime' else None
        self._period_ns = int(round(1e9 / cfg.rate_hz))
        self._frozen = False
        self._ahead_of = -1   # the line step the next step was last solved ahead from
        self._stage = None   # the last sample's stage times (_advance_to -> _answered)
        self._t0_wall = 0
        self.final = False
        self._create_io()
        self.graph = GraphWatch(self, {'contact_force': 'geometry_msgs/msg/WrenchStamped'})
        self.add_on_set_parameters_callback(on_set(
            CATENARY, lambda: dataclasses.asdict(self.cfg), self._apply))
        # numpy's percentile code loads on its first call, which took 19-90 ms here: in
        # the first diagnostics after t0 that stalled the answers (15 steps bridged).
        percentiles_us(np.arange(2, dtype=np.int64))
        self.create_timer(POLL_IDLE_S / 2, self._check_pending)
        self._diag_timer = self.create_timer(cfg.diagnostics_period_s,
                                             self._publish_diagnostics)
        geo = catenary.geometry()
        extent = (f'{geo.period:g} m section repeated without end'
                  if geo.period is not None else f'{catenary.length:g} m')
        if geo.sections:
            extent = f'{len(geo.sections)} sections, ' + extent
        built = getattr(catenary, 'deviation', None)
        if built is not None:
            extent += f', as built: {built.name}, seed {built.seed}'
        self.get_logger().info(
            f'{cfg.mode}: line {catenary.name!r} ({extent}, {type(catenary).__name__}) at '
            f'{cfg.speed_kmh:g} km/h from {cfg.start_position:g} m, {cfg.rate_hz:g} Hz')
        if cfg.mode == 'realtime' and getattr(catenary, 'refactors_at_shifts', False):
            self.get_logger().warning(
                'this line has more distinct FE windows than are kept factorised (a line '
                'of sections), or builds each window at its shift (a geometry deviation): '
                'the ticks where the window moves into one of them pay its build or '
                'factorisation (about 0.1 s; docs/lines.md) and overrun '
                '(physics/catenary/window.py)')

    def _create_io(self) -> None:
        qos = stream_qos(self.cfg.mode)
        if self.n_p == 1:
            self.pub_wire = self.create_publisher(JointState, 'wire/excitation', qos)
            self.pub_odom = self.create_publisher(Odometry, 'train/odometry', qos)
        self.pub_geo = self.create_publisher(String, 'line/geometry', LATCHED_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'line/markers', LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        reader = loop_reader_qos(self.cfg.mode)
        if self.n_p == 1:
            # Raw: the force is read from the sample's bytes (nodes.raw).
            self.loss = [ReaderLoss('contact_force', reader.depth)]
            self.sub_force = self.create_subscription(
                WrenchStamped, 'contact_force', self._on_force, reader, raw=True,
                event_callbacks=lost_events(self.loss[0]))
            self.subs = [self.sub_force]
        else:
            self._create_multi_io(qos, reader)
        self.geometry = geometry_json(self.line, self.cfg.rate_hz, self.cfg.run_id)
        self.pub_geo.publish(String(data=json.dumps(self.geometry)))
        self.pub_markers.publish(markers(self.geometry, self.cfg.frame_id, self.line))
        # Serialized once; each step writes its stamp and numbers into the bytes.
        names = [WIRE_JOINT, *WIRE_SLOT_JOINTS] if self.wired else [WIRE_JOINT]
        zeros = [0.0] * len(names)
        wire = JointState(name=names, position=zeros, velocity=zeros, effort=zeros)
        wire.header.frame_id = self.cfg.frame_id
        odom = Odometry()
        odom.header.frame_id = self.cfg.frame_id
        odom.child_frame_id = 'contact_point'
        odom.pose.pose.orientation.w = 1.0
        pubs = [(self.pub_wire, self.pub_odom)] if self.n_p == 1 else \
            list(zip(self.pub_wires, self.pub_odoms))
        put, n_values = (_put_wires, 3 * len(names)) if self.wired else (_put_wire, 3)
        self._wires = [Writer(pw, wire, header_stamp, put, n_values) for pw, _ in pubs]
        self._odoms = [Writer(po, odom, header_stamp, _put_odometry, 2) for _, po in pubs]

    def _apply(self, name: str, value) -> None:
        """Take a run-time parameter change (validated by params.on_set)."""
        self.cfg = dataclasses.replace(self.cfg, **{name: value})
        if name == 'diagnostics_period_s':
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(value, self._publish_diagnostics)

    def _create_multi_io(self, qos, reader) -> None:
        """Streams of pantographs 1..N under pantograph_i/ (see the module docstring)."""
        self.pub_wires, self.pub_odoms, self.subs, self.loss = [], [], [], []
        for i in range(self.n_p):
            ns = f'pantograph_{i + 1}/'
            self.pub_wires.append(self.create_publisher(JointState, ns + 'wire/excitation',
                                                        qos))
            self.pub_odoms.append(self.create_publisher(Odometry, ns + 'train/odometry', qos))
            self.loss.append(ReaderLoss(ns + 'contact_force', reader.depth))
            self.subs.append(self.create_subscription(
                WrenchStamped, ns + 'contact_force',
                lambda data, i=i: self._on_force_i(i, data), reader, raw=True,
                event_callbacks=lost_events(self.loss[i])))
        self.sub_force = self.subs[0]
        self.pub_wire, self.pub_odom = self.pub_wires[0], self.pub_odoms[0]
        # Each pantograph's force at the line's step (its newest sample for that step or
        # an earlier one), and its samples for later steps, (step, force) in order.
        self.forces = [float('nan')] * self.n_p
        self.ahead = [deque() for _ in range(self.n_p)]
        self.latest = [-1] * self.n_p  # the newest step each pantograph sent
        self.t0_forces = [None] * self.n_p
        self.pending_multi = [None] * self.n_p  # t0 samples held until the conditions

    def _conditions_met(self) -> bool:
        own = (self.pub_wire, self.pub_odom, self.pub_geo)
        if self.n_p > 1:
            own = (*self.pub_wires, *self.pub_odoms, self.pub_geo)
        return conditions_met(self, self.conditions, own)

    def idle(self) -> None:
        """Check from run_node's loop when the timer is overdue."""
        if CatenaryNode._check_pending.overdue(self):
            self._check_pending()

    @every(POLL_IDLE_S / 2)
    def _check_pending(self) -> None:
        if self.pending is not None and self._conditions_met():
            msg, self.pending = self.pending, None
            self._on_force(msg)
        if self.n_p > 1 and any(m is not None for m in self.pending_multi) \
                and self._conditions_met():
            held, self.pending_multi = self.pending_multi, [None] * self.n_p
            for i, msg in enumerate(held):
                if msg is not None:
                    self._on_force_i(i, msg)
        if self.started and time.monotonic() - self.last_sample_wall > POLL_IDLE_S:
            # Idle: a sample may sit in the reader without an executor event (see
            # common.take_pending); the pantograph would wait for its answer for ever.
            got, age = 0, 0.0
            for i, sub in enumerate(self.subs):
                cb = self._on_force if self.n_p == 1 else (
                    lambda msg, i=i: self._on_force_i(i, msg))
                g, a = take_pending(sub, cb)
                got, age = got + g, max(age, a)
            if got:
                self.stats.polled += got
                self.get_logger().warning(
                    f'took {got} contact_force sample(s) the executor had not delivered, '
                    f'{age * 1e3:.0f} ms in the reader ({self.stats.polled} so far)',
                    throttle_duration_sec=1.0)

    def _lag(self, n: int) -> None:
        if self.collector is None:
            return  # lockstep: steps are not paced by the wall clock
        lag = (time.monotonic_ns() - self._t0_wall) // self._period_ns - n
        if lag > self.stats.max_lag:
            self.stats.max_lag = lag

    def _before_t0_answer(self) -> None:
        """Realtime: freeze the heap now, while the pantograph waits for its t0 answer.

        Done after the answer, the collection stalled the first samples of the run for
        27 ms (22 steps bridged, measured): the handshake has time for it, a tick has not.
        """
        if self.collector is not None and not self._frozen:
            self._freeze_heap()

    def _freeze_heap(self) -> None:
        """Realtime, once the line runs: freeze the start-up heap, no automatic gc."""
        self._frozen = True
        gc.collect()
        gc.freeze()
        gc.disable()

    def _on_force(self, data: bytes) -> None:
        t_in = time.monotonic_ns()
        got = self._force_of(data)
        if got is not None:
            self._answer(data, *got)
            self._answered(t_in)

    def _on_force_i(self, i: int, data: bytes) -> None:
        t_in = time.monotonic_ns()
        got = self._force_of(data)
        if got is not None and self._answer_multi(i, data, *got):
            self._answered(t_in)

    def _force_of(self, data: bytes) -> tuple[int, float] | None:
        """(stamp ns, force) of a raw contact_force sample; None (counted) if unreadable."""
        got = decode_or_deserialize(data, WrenchStamped, wrench_force, _force_of_msg)
        if got is None:
            self.activity += 1
            self.stats.unreadable += 1
            self.get_logger().error(f'unreadable contact_force sample ({len(data)} bytes, '
                                    'not a WrenchStamped in CDR): ignored',
                                    throttle_duration_sec=1.0)
        return got

    def _answered(self, t_in: int) -> None:
        # Time the answer, then use what is left of the tick for a garbage collection.
        st = self.stats
        done = time.monotonic_ns()
        if self.line.n > 0:  # the t0 answer settles the line (and freezes the heap)
            st.cost[st.costs % RING] = done - t_in
            st.costs += 1
        if self._stage is not None:   # a line step of one contact point (_advance_to)
            t_step, t_stepped, t_wire = self._stage
            st.stages[st.stages_n % STAGE_RING] = (t_step - t_in, t_wire - t_stepped,
                                                   done - t_wire)
            st.stages_n += 1
            self._stage = None
        if self.started:
            self._predict_ahead()
        if self.collector is not None:
            if not self._frozen:
                if self.started:
                    self._freeze_heap()
                return
            self.collector.collect(self._period_ns - (time.monotonic_ns() - t_in))

    def _predict_ahead(self) -> None:
        """Solve the next step's force-free part now, the answer being out.

        The pantograph then waits only for the part the force enters; the next step's
        result is the same to the bit (Catenary.predict_ahead). Timed apart from the step.
        """
        if self.line.n == self._ahead_of:
            return   # a re-sent or refused sample: the line did not move
        self._ahead_of = self.line.n
        t0, c0 = time.monotonic_ns(), time.thread_time_ns()
        if self.line.predict_ahead():
            self.stats.ahead_done(time.monotonic_ns() - t0, time.thread_time_ns() - c0)

    def _answer_multi(self, i: int, msg: bytes, t: int, f: float) -> bool:
        """Take pantograph i's sample ``msg`` (stamp ``t`` ns, force ``f``).

        Returns whether the line stepped and answered all.
        """
        self.activity += 1
        self.last_sample_wall = time.monotonic()
        if not math.isfinite(f):
            self.stats.bad += 1
            self.get_logger().error(f'pantograph {i + 1}: non-finite contact force {f!r} at '
                                    f't={t / 1e9:.6f} s: ignored', throttle_duration_sec=1.0)
            return False
        n = step_of(t, self.cfg.rate_hz)
        if n == 0:
            return self._answer_multi_t0(i, msg, f)
        if not self._takes_multi(i, n, t):
            return False
        line = self.line
        self.latest[i] = n
        ahead = self.ahead[i]
        if ahead and ahead[-1][0] == n:
            ahead[-1] = (n, f)   # a re-send of a step the line has not reached
        else:
            ahead.append((n, f))
        if len(ahead) > AHEAD_MAX:
            self.forces[i] = ahead.popleft()[1]
        target = min(self.latest)
        if target <= line.n:
            return False  # waiting for the other pantographs' samples of this step
        self.stats.gaps += target - line.n - 1
        t_phys, c_phys = time.monotonic_ns(), time.thread_time_ns()
        while line.n < target:
            self._forces_at(line.n + 1)
            line.advance_multi(self.forces)
        self.stats.physics_done(time.monotonic_ns() - t_phys, time.thread_time_ns() - c_phys)
        self.stats.samples += 1
        self._publish_all(target)
        return True

    def _forces_at(self, k: int) -> None:
        """Set each pantograph's force for line step ``k``: its newest sample up to ``k``.

        As with one pantograph (``_advance_to``), over a pantograph's missed steps its last
        force is held, and a sample drives its own step and the later ones only: not the
        steps before it, whether they were missed or wait for another pantograph's sample.
        """
        for i, ahead in enumerate(self.ahead):
            while ahead and ahead[0][0] <= k:
                self.forces[i] = ahead.popleft()[1]

    def _answer_multi_t0(self, i: int, msg: bytes, f: float) -> bool:
        """Collect pantograph i's t0 force; once all are in, start the line and answer."""
        st, line = self.stats, self.line
        if self.started:
            if line.n == 0:
                st.duplicates += 1
                self._publish_i(i, 0)
            else:
                st.old += 1  # one pantograph restarting alone cannot restart the line
                self.get_logger().warning(f'pantograph {i + 1} sent t0 again at line step '
                                          f'{line.n}: ignored', throttle_duration_sec=1.0)
            return False
        if not self._conditions_met():
            self.pending_multi[i] = msg
            return False
        self.t0_forces[i] = f
        if any(x is None for x in self.t0_forces):
            return False
        self.forces = list(self.t0_forces)
        line.start_multi(self.forces)
        self.latest = [0] * self.n_p
        self.started = True
        self._before_t0_answer()
        self._publish_all(0)
        self._t0_wall = time.monotonic_ns()
        return True

    def _takes_multi(self, i: int, n: int, t: int) -> bool:
        """Whether pantograph i's sample for step ``n`` (> 0, stamp ``t``) is a new one.

        A re-send of the line's step is answered again; one before the start, an older
        one or one past the end of the line is refused. A new one is counted (lag, loss).
        """
        st, line = self.stats, self.line
        if not self.started:
            st.old += 1
            return False
        if n <= line.n:
            if n == line.n:
                st.duplicates += 1
                self._publish_i(i, n)
            else:
                st.old += 1
            return False
        if n < self.latest[i]:
            st.old += 1
            return False
        self._lag(n)
        self.loss[i].took(None, t)
        if n > self.latest[i] + 1 and self.latest[i] >= 0:
            self.loss[i].stamp_gap(n - self.latest[i] - 1)
        last = line.x0 + line.speed * n * line.dt
        if last > line.catenary.length + 1e-9:
            st.end_refused += 1
            self.get_logger().error(
                f'step {n} would take the train to {last:.3f} m, past the end of the line '
                f'({line.catenary.length:g} m): refused', throttle_duration_sec=1.0)
            return False
        return True

    def _publish_all(self, n: int) -> None:
        """Every pantograph's wire state (they close the loops), then the odometries.

        As with one pantograph, the odometry starts at t1 (the t0 answer is the wire).
        """
        wires = self.line.catenary.wires()
        for i in range(self.n_p):
            self._publish_wire_i(i, n, *wires[i])
        if n > 0:
            for i in range(self.n_p):
                self._publish_odom_i(i, n)

    def _publish_i(self, i: int, n: int) -> None:
        """Publish pantograph i's wire state (and odometry after t0) at step n."""
        self._publish_wire_i(i, n, *self.line.catenary.wires()[i])
        if n > 0:
            self._publish_odom_i(i, n)

    def _publish_wire_i(self, i: int, n: int, z: float, v: float) -> None:
        self._wires[i].publish(step_ns(n, self.cfg.rate_hz), float(z), float(v),
                               float(self.forces[i]))

    def _publish_odom_i(self, i: int, n: int) -> None:
        self._odoms[i].publish(step_ns(n, self.cfg.rate_hz), float(self.line.positions[i]),
                               float(self.line.speed))

    def _answer(self, msg: bytes, t: int, f: float) -> None:
        """Take the sample ``msg`` (stamp ``t`` ns, force ``f``)."""
        self.activity += 1
        self.last_sample_wall = time.monotonic()
        if not math.isfinite(f):
            self.stats.bad += 1
            self.get_logger().error(f'non-finite contact force {f!r} at t={t / 1e9:.6f} s: '
                                    'ignored', throttle_duration_sec=1.0)
            return
        n = step_of(t, self.cfg.rate_hz)
        if n == 0:
            self._answer_t0(msg, f)
        elif self._moves_line(n):
            self._advance_to(n, t, f)

    def _answer_t0(self, msg: bytes, f: float) -> None:
        """Start (or restart) the line under the t0 force and answer with the t0 wire."""
        line = self.line
        if not self._conditions_met():
            self.pending = msg
            return
        if self.started and line.n == 0:
            self.stats.duplicates += 1  # a re-sent t0 sample: the same answer again
            self._publish_wire(0, *line.catenary.wire(), self.force)
            return
        if self.started:
            self.graph.check()  # a t0 after the start: whose is it?
        if self.started and self.graph.has_foreign('contact_force'):
            # Another run's t0, most likely: restarting would mix the two runs.
            self.stats.foreign += 1
            self.get_logger().error('contact_force at t0 again while a foreign publisher '
                                    'is on the topic: refused', throttle_duration_sec=1.0)
            return
        if self.started:
            self.stats.restarts += 1
            self.get_logger().warning('contact_force at t0 again: line restarted')
        self.force = f
        if self.wired:
            line.start_wires(f)
            z, v = line.catenary.wire()
        else:
            z, v = line.start(f)
        if not self.started:
            self.graph.pin('contact_force')  # the pantograph of this run sent t0
        self.started = True
        self._before_t0_answer()
        self._publish_wire(0, z, v, f)
        self._t0_wall = time.monotonic_ns()

    def _moves_line(self, n: int) -> bool:
        """Whether the sample for step ``n`` (> 0) advances the line.

        A re-send of the current step is answered again; a sample before the start, an
        older one, a foreign jump in lockstep or one past the end of the line is refused.
        """
        line = self.line
        if not self.started:
            self.stats.old += 1
            return False
        if n == line.n:
            self.stats.duplicates += 1
            self._publish(n)
            return False
        if n < line.n:
            self.stats.old += 1
            return False
        if n > line.n + 1 and self.cfg.mode == 'lockstep' and \
                self.graph.has_foreign('contact_force'):
            # Lockstep never skips a step: a jump is another run's sample.
            self.stats.foreign += 1
            self.get_logger().error(f'contact_force for step {n} at step {line.n} while a '
                                    'foreign publisher is on the topic: refused',
                                    throttle_duration_sec=1.0)
            return False
        last = line.position_at(n)
        if last > line.catenary.length + 1e-9:
            self.stats.end_refused += 1
            self.get_logger().error(
                f'step {n} would take the train to {last:.3f} m, past the end of the line '
                f'({line.catenary.length:g} m): refused', throttle_duration_sec=1.0)
            return False
        return True

    def _advance_to(self, n: int, t: int, f: float) -> None:
        """Advance the line to step ``n``, the last step under ``f``; answer.

        Over a gap (the samples of the steps before ``n`` were lost or never sent) the
        line holds the last force it had, as a zero-order hold does: the new sample is of
        step ``n`` alone. Held over the gap instead, a new sample that a stalled rig sent
        with an inertia error (438 N measured against a true 200 N, after 40 missed
        samples) pushed the wire for 40 ms and set the HIL loop bouncing (true landings
        of 602 N before contact_chatter tripped).
        """
        line = self.line
        self.stats.gaps += n - line.n - 1
        self._lag(n)
        self.loss[0].took(None, t)
        if n > line.n + 1:
            self.loss[0].stamp_gap(n - line.n - 1)
        held = self.force if math.isfinite(self.force) else f
        self.force = f
        t_phys, c_phys = time.monotonic_ns(), time.thread_time_ns()
        while line.n < n:
            fn = f if line.n == n - 1 else held
            if self.wired:
                line.advance_split(fn, line.catenary.contact_stiffness)
            else:
                line.advance(fn)
        t_stepped = time.monotonic_ns()
        self.stats.physics_done(t_stepped - t_phys, time.thread_time_ns() - c_phys)
        self.stats.samples += 1
        t_wire = self._publish(n)
        self._stage = (t_phys, t_stepped, t_wire)

    def _publish(self, n: int) -> int:
        # The wire state first: it closes the loop; the odometry is off the critical path.
        # Returns the time the wire state was out (monotonic ns).
        z, v = self.line.catenary.wire()
        self._publish_wire(n, z, v, self.force)
        t_wire = time.monotonic_ns()
        self._odoms[0].publish(step_ns(n, self.cfg.rate_hz), float(self.line.position),
                               float(self.line.speed_now))
        return t_wire

    def _publish_wire(self, n: int, z: float, v: float, f: float) -> None:
        if self.wired:   # the lower wire, then each wire slot with its share of f
            values = [float(z), float(v), float(f)]
            for w, fw in zip(self.line.catenary.wire_states(),
                             self.line.catenary.wire_forces()):
                values += [float(w[0]), float(w[1]), float(fw)] if w is not None \
                    else [math.nan, math.nan, 0.0]
            self._wires[0].publish(step_ns(n, self.cfg.rate_hz), *values)
            return
        self._wires[0].publish(step_ns(n, self.cfg.rate_hz), float(z), float(v), float(f))

    def _publish_diagnostics(self) -> None:
        line = self.line
        self.graph.check()
        found = self.graph.level()
        if found == ERROR:
            level, text = ERROR, self.graph.values()['foreign']
        elif self.stats.end_refused:
            level, text = ERROR, 'end of the line reached'
        elif self.stats.bad:
            level, text = ERROR, f'{self.stats.bad} non-finite forces refused'
        elif self.stats.unreadable:
            level, text = ERROR, f'{self.stats.unreadable} unreadable samples refused'
        elif not self.started:
            level, text = WARN, 'waiting for the first contact_force'
        elif self.stats.gaps:
            level, text = WARN, f'{self.stats.gaps} steps bridged over lost samples'
        elif found is not None:
            level, text = found, self.graph.values()['wrong_type']
        else:
            level, text = OK, f'x={line.position:.2f} m, t={line.time:.3f} s'
        st = self.stats
        values = {'step': line.n, 'time_s': line.time, 'position_m': line.position,
                  'speed_kmh': line.speed * 3.6, 'force_n': self.force,
                  'samples': st.samples, 'resent': st.duplicates, 'old': st.old,
                  'gaps': st.gaps, 'polled': st.polled, 'refused_nonfinite': st.bad,
                  'refused_unreadable': st.unreadable,
                  'refused_end_of_line': st.end_refused, 'restarts': st.restarts,
                  'gc_runs': st.gc_runs, 'max_lag_steps': st.max_lag,
                  'refused_foreign': st.foreign, 'run_id': self.cfg.run_id,
                  'final': self.final, **self.graph.values()}
        for q, v in st.cost_us(None if self.final else DIAG_SAMPLES).items():
            values[f'step_{q}_us'] = v
        for loss in self.loss:
            values.update(loss.values())
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'line'), level, text, values,
                             hardware_id=line.catenary.name)]
        self.pub_diag.publish(msg)

    def finish(self, interrupted: bool) -> None:
        """Make sure the last states reached every reliable subscriber."""
        if self.cfg.mode == 'lockstep':
            pubs = (self.pub_odom, self.pub_wire) if self.n_p == 1 else (
                *self.pub_odoms, *self.pub_wires)
            for pub in pubs:
                if not pub.wait_for_all_acked(Duration(seconds=5.0)):
                    self.get_logger().warning(f'{pub.topic_name}: not every subscriber '
                                              'acknowledged the last samples within 5 s')
        self.final = True
        self._publish_diagnostics()
        # The monitor judges the run on these final values: make sure they arrive.
        self.pub_diag.wait_for_all_acked(Duration(seconds=1.0))
        st = self.stats
        c, ph, pc = st.cost_us(), st.physics_us(), st.physics_cpu_us()
        ah, ac = st.ahead_us(), st.ahead_cpu_us()
        ahead = (f'; solved ahead {st.ahead_n} times, p50 {ah["p50"]:.0f} us p99 '
                 f'{ah["p99"]:.0f} us wall, p99 {ac["p99"]:.0f} us CPU') if st.ahead_n else ''
        self.get_logger().info(f'line at step {self.line.n} (t={self.line.time:.3f} s, '
                               f'x={self.line.position:.2f} m); {st.duplicates} re-sent, '
                               f'{st.gaps} bridged, {st.polled} polled; step p50 '
                               f'{c["p50"]:.0f} us p99 {c["p99"]:.0f} us max {c["max"]:.0f} us '
                               f'(line model p50 {ph["p50"]:.0f} us wall, {pc["p50"]:.0f} us '
                               f'CPU; p99 {ph["p99"]:.0f} / {pc["p99"]:.0f} us){ahead}')
        if self.cfg.report_path:
            # (panto run puts it in the bag folder: a folder the recorder could not
            # write is one ERROR line of the catenary's too, not a traceback.)
            write_report(self, self.cfg.report_path, {
                'catenary': self.line.catenary.name, 'mode': self.cfg.mode,
                'steps': self.line.n, 'position_m': self.line.position,
                'samples': st.samples, 'resent': st.duplicates, 'old': st.old,
                'gaps': st.gaps, 'polled': st.polled, 'refused_nonfinite': st.bad,
                'refused_unreadable': st.unreadable,
                'refused_end_of_line': st.end_refused, 'restarts': st.restarts,
                'step_us': c, 'physics_us': ph, 'physics_cpu_us': pc,
                'ahead_n': st.ahead_n, 'ahead_us': ah, 'ahead_cpu_us': ac,
                'stages_us': st.stages_us(), 'gc_runs': st.gc_runs,
                'gc_max_us': st.gc_max_ns / 1e3, 'max_lag_steps': st.max_lag,
                'readers': {loss.topic: loss.as_dict() for loss in self.loss},
                'interrupted': interrupted}, 'line report')


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros catenary``."""
    return run_node(CatenaryNode, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
