"""pantograph_sim: the simulated pantograph that stands in for the rig's pantograph.

Runs the configured pantograph model and the penalty contact as ``PantographSide`` of
panto_ros.physics.simulation, the object the batch simulator uses, so the values that
cross DDS are the batch values. Publishes ``contact_force``, ``panhead/state``,
``/diagnostics`` (and ``/clock`` in lockstep); subscribes ``wire/excitation`` and
``actuator/command`` (topics and QoS: docs/hil_protocol.md). The loop is a
``LockstepLoop`` (equals ``simulate()``) or a ``RealtimeLoop`` (absolute deadlines) of
panto_ros.nodes.loops; parameters: ``params.PANTOGRAPH_SIM``. The handshake at t0,
re-sends, the watchdog and its safe behaviour are in docs/hil_protocol.md. When the t0
wire state carries each contact wire (``WIRE_SLOT_JOINTS``: a line with overlaps) the
panhead presses on each (``PantographSide.advance_wires``) and the force is their sum.
"""

from __future__ import annotations

import array
import dataclasses
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from panto_ros.config import load_pantograph
from panto_ros.nodes.common import (
    COMMAND_QOS,
    DIAGNOSTICS_QOS,
    ERROR,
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
    write_report,
)
from panto_ros.nodes.loops import LOOPS, LoopStats
from panto_ros.nodes.params import PANTOGRAPH_SIM, declare, on_set
from panto_ros.nodes.raw import Writer, decode_or_deserialize, header_stamp, joint_entry
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import PantographSide

SUPERVISE_S = 0.02  # period of the supervision (handshake, re-sends, overdue poll)
#: Samples behind the percentiles in /diagnostics (the reports at exit use them all).
DIAG_SAMPLES = 2000


# What the Writers and the wire decoder write and read (nodes.raw).
def _clock_stamp(msg):
    return msg.clock


def _put_force(msg, values) -> None:
    msg.wrench.force.z = values[0]


def _put_state(msg, values) -> None:
    n = len(msg.position)
    msg.position[:] = array.array('d', values[:n])
    msg.velocity[:] = array.array('d', values[n:2 * n])
    msg.effort[:] = array.array('d', values[2 * n:])


def _put_nothing(msg, values) -> None:
    pass


def _wire_entry(data: bytes) -> tuple[int, float, float] | None:
    return joint_entry(data, WIRE_JOINT)


def _slot_entries(data: bytes) -> list | None:
    got = [joint_entry(data, name) for name in WIRE_SLOT_JOINTS]
    return None if all(g is None for g in got) else got


def _slot_entries_of(msg: JointState) -> list | None:
    got = []
    for name in WIRE_SLOT_JOINTS:
        try:
            i = msg.name.index(name)
            got.append((0, msg.position[i], msg.velocity[i]))
        except (ValueError, IndexError):
            got.append(None)
    return None if all(g is None for g in got) else got


def _slots(entries) -> list | None:
    """Per wire slot (z, v), None where the wire is absent (NaN); None: one wire."""
    if entries is None:
        return None
    return [(e[1], e[2]) if e is not None and math.isfinite(e[1]) and math.isfinite(e[2])
            else None for e in entries]


def _wire_entry_of(msg: JointState) -> tuple[int, float, float] | None:
    try:
        i = msg.name.index(WIRE_JOINT)
        return stamp_ns(msg.header.stamp), msg.position[i], msg.velocity[i]
    except (ValueError, IndexError):
        return None


class PantographSim(PantoNode):
    """The configured pantograph in a realtime or lockstep loop."""

    def __init__(self):
        super().__init__('pantograph_sim')
        self.cfg = cfg = declare(self, PANTOGRAPH_SIM)
        self.n_steps = int(round(cfg.duration_s * cfg.rate_hz)) if cfg.duration_s > 0 \
            else None
        self.pantograph = load_pantograph(cfg.pantograph)
        if cfg.speed_kmh > 0:
            # As simulate() does: the model follows the train speed (aerodynamics).
            self.pantograph.set_speed(cfg.speed_kmh / 3.6)
        self.side = PantographSide(self.pantograph,
                                   PenaltyContact(cfg.contact_stiffness, cfg.contact_damping),
                                   1.0 / cfg.rate_hz, cfg.substeps, cfg.exact)
        self.loop = LOOPS[cfg.mode](self)
        self.stats = LoopStats()
        self.state = 'waiting'  # -> handshake -> running -> done
        self.n = 0  # steps taken; the pantograph is at t_n
        # (stamp ns, z, v, monotonic ns at arrival, per wire slot (z, v) or None on a line
        # with overlaps, else None): one tuple, so the realtime tick reads one sample.
        self.wire = None
        # A line with overlaps sends each contact wire too (WIRE_SLOT_JOINTS): then the
        # force is the sum of the penalty forces on each (PantographSide.advance_wires).
        self.multi_wire = False
        self.command = 0.0
        self.stale = False
        self.conditions = parse_wait_for(cfg.wait_for)
        self.final = False  # the last diagnostics (in finish) carry final=True
        self._create_io()
        self.graph = GraphWatch(self, {'wire/excitation': 'sensor_msgs/msg/JointState',
                                       'actuator/command': 'geometry_msgs/msg/WrenchStamped'})
        self.add_on_set_parameters_callback(on_set(
            PANTOGRAPH_SIM, lambda: dataclasses.asdict(self.cfg), self._apply))
        self.create_timer(SUPERVISE_S, self._supervise)
        self._diag_timer = self.create_timer(cfg.diagnostics_period_s,
                                             self._publish_diagnostics)
        self.get_logger().info(
            f'{cfg.mode} at {cfg.rate_hz:g} Hz, pantograph {self.pantograph.name!r} '
            f'({", ".join(self.pantograph.dof_names)}), '
            f'{"until stopped" if self.n_steps is None else f"{self.n_steps} steps"}; '
            f'waiting for {", ".join(f"{t}>={n}" for t, n in self.conditions) or "a wire"}')

    def _create_io(self) -> None:
        qos = stream_qos(self.cfg.mode)
        self.pub_force = self.create_publisher(WrenchStamped, 'contact_force', qos)
        self.pub_state = self.create_publisher(JointState, 'panhead/state', qos)
        self.pub_clock = (self.create_publisher(Clock, '/clock', qos)
                          if self.loop.publishes_clock and self.cfg.publish_clock else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        # Raw: the wire state is read from its bytes (nodes.raw), not converted by rclpy.
        # Its losses counted (common.ReaderLoss; a step the catenary bridged sends no
        # wire state, so gaps in the stamps are not this reader's).
        reader = loop_reader_qos(self.cfg.mode)
        self.wire_loss = ReaderLoss('wire/excitation', reader.depth)
        self.sub_wire = self.create_subscription(JointState, 'wire/excitation',
                                                 self.on_wire, reader, raw=True,
                                                 event_callbacks=lost_events(self.wire_loss))
        self.create_subscription(WrenchStamped, 'actuator/command', self._on_command,
                                 COMMAND_QOS)
        # The messages are serialized once; each step writes its stamp and numbers into
        # their bytes (nodes.raw.Writer).
        force = WrenchStamped()
        force.header.frame_id = self.cfg.frame_id
        self._out_force = Writer(self.pub_force, force, header_stamp, _put_force, 1)
        n = len(self.pantograph.dof_names)
        state = JointState()
        state.header.frame_id = self.cfg.frame_id
        state.name = list(self.pantograph.dof_names)
        state.position = array.array('d', bytes(8 * n))
        state.velocity = array.array('d', bytes(8 * n))
        state.effort = array.array('d', bytes(8 * n))
        self._out_state = Writer(self.pub_state, state, header_stamp, _put_state, 3 * n)
        self._out_clock = (Writer(self.pub_clock, Clock(), _clock_stamp, _put_nothing, 0)
                           if self.pub_clock is not None else None)

    def _apply(self, name: str, value) -> None:
        """Take a run-time parameter change (validated by params.on_set)."""
        self.cfg = dataclasses.replace(self.cfg, **{name: value})
        if name == 'diagnostics_period_s':
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(value, self._publish_diagnostics)

    # --- inputs -------------------------------------------------------------------------

    def _on_command(self, msg: WrenchStamped) -> None:
        self.activity += 1
        f = msg.wrench.force.z
        limit = self.cfg.command_limit
        if not math.isfinite(f) or abs(f) > limit:
            self.stats.rejected += 1
            self.get_logger().warning(
                f'refused actuator command {f!r} N (finite, |f| <= {limit:g} N required); '
                f'keeping {self.command:g} N; {self.stats.rejected} refused so far',
                throttle_duration_sec=1.0)
            return
        self.command = float(f)
        self.stats.commands += 1

    def on_wire(self, data: bytes) -> None:
        """Take a wire state: the t0 answer closes the loop, later ones drive it."""
        self.activity += 1
        entry = decode_or_deserialize(data, JointState, _wire_entry, _wire_entry_of)
        if entry is None:
            self.stats.bad_wire += 1
            self.get_logger().warning(
                f'wire/excitation without a {WIRE_JOINT!r} position and velocity (or not a '
                'JointState in CDR): ignored', throttle_duration_sec=1.0)
            return
        t, z, v = entry
        self.wire_loss.took(None, t)
        if not (math.isfinite(z) and math.isfinite(v)):
            self.stats.bad_wire += 1
            self.get_logger().warning(f'non-finite wire state ({z!r}, {v!r}): ignored',
                                      throttle_duration_sec=1.0)
            return
        if self.state == 'handshake' and t == 0:
            self.multi_wire = _slots(decode_or_deserialize(
                data, JointState, _slot_entries, _slot_entries_of)) is not None
        wires = None
        if self.multi_wire:
            wires = _slots(decode_or_deserialize(data, JointState, _slot_entries,
                                                 _slot_entries_of))
            if wires is None or all(w is None for w in wires):
                self.stats.bad_wire += 1
                self.get_logger().warning('wire/excitation without its contact wires '
                                          f'{WIRE_SLOT_JOINTS}: ignored',
                                          throttle_duration_sec=1.0)
                return
        now = time.monotonic_ns()
        self.wire = (t, z, v, now, wires)
        if self.state == 'running':
            self.stats.answered(step_of(t, self.cfg.rate_hz), self.n, now)
            self.loop.on_wire(t, z, v)
        elif self.state == 'handshake' and t == 0:
            self._begin(z, v)

    # --- the loop -----------------------------------------------------------------------

    def _conditions_met(self) -> bool:
        if self.sub_wire.get_publisher_count() < 1:
            return False
        own = [p for p in (self.pub_force, self.pub_state, self.pub_clock) if p is not None]
        return conditions_met(self, self.conditions, own)

    def idle(self) -> None:
        """Supervise from run_node's loop when the 20 ms timer is overdue."""
        if PantographSim._supervise.overdue(self):
            self._supervise()

    @every(SUPERVISE_S)
    def _supervise(self) -> None:
        """Start the handshake, re-send the unanswered t0 force, supervise the loop."""
        now = time.monotonic()
        cfg, stats = self.cfg, self.stats
        if self.state in ('waiting', 'handshake') and cfg.start_timeout_s > 0 \
                and now - stats.created > cfg.start_timeout_s:
            self.get_logger().error(
                f'the loop did not close within start_timeout_s={cfg.start_timeout_s:g} s '
                f'(state {self.state}); is the catenary node running on this domain?')
            self.exit_code = 1
            self.done = True
        elif self.state == 'waiting':
            if self._conditions_met():
                f0 = self.side.initial_force(0.0)
                self.state = 'handshake'
                if hasattr(self.loop, 'prepare'):
                    self.loop.prepare()
                self.publish_force(0, f0)
                self.get_logger().info(f'peers matched; initial static force {f0:.3f} N')
        elif self.state == 'handshake':
            # A reliable writer matched to the catenary does not lose t0: the usual
            # reason for no answer yet is the catenary waiting for its own listeners.
            if now - stats.last_sent > cfg.handshake_retry_s:
                stats.retransmits += 1
                self.publish_force(0, self.side.initial_force(0.0))
        elif self.state == 'running':
            self.loop.supervise(now)

    def publish_force(self, n: int, f: float) -> None:
        """Publish the contact force at step ``n``."""
        self.stats.sent(n)
        self._out_force.publish(step_ns(n, self.cfg.rate_hz), float(f))

    def publish_state(self, n: int, fa: float) -> None:
        """Publish the pantograph state (and /clock in lockstep) at step ``n``."""
        x = self.side.x
        t_ns = step_ns(n, self.cfg.rate_hz)
        p = self.pantograph
        self._out_state.publish(t_ns, *p.positions(x), *p.velocities(x),
                                *p.efforts(x, self.side.force, fa))
        if self._out_clock is not None:
            self._out_clock.publish(t_ns)

    def advance_side(self, z: float, v: float, fa: float, wires=None, age: float = 0.0,
                     hold: bool = False) -> float:
        """Advance the pantograph one tick on the wire (z, v); return the contact force.

        On a line with overlaps, on every wire of ``wires`` (the sample's, ``wire[4]``)
        instead, each moved on by ``age`` s at its rate (held still, rate 0, with
        ``hold``) as the loop moves the single wire; the force is the sum of the wires'.
        """
        if wires is None:
            return self.side.advance(z, v, fa)
        ws = [None if w is None else ((w[0], 0.0) if hold else (w[0] + w[1] * age, w[1]))
              for w in wires]
        return sum(self.side.advance_wires(ws, fa))

    def _begin(self, z: float, v: float) -> None:
        """Settle on the wire at t0 and start the loop."""
        if self.multi_wire:
            self.side.start_wires(self.wire[4])
        else:
            self.side.start(z, v)
        self.n = 0
        self.state = 'running'
        # The catenary that answered t0 is this run's; commands may come from anyone.
        self.graph.pin('wire/excitation')
        self.stats.started_wall = self.stats.step_wall = time.monotonic()
        self.publish_state(0, self.command)
        self.get_logger().info(f'loop closed: wire at t0 {z * 1e3:.3f} mm; running')
        if self.n_steps == 0:
            self.complete()
        else:
            self.loop.start(z, v)

    def complete(self) -> None:
        """End the run: the last step is done."""
        if self.state != 'done':
            self.state = 'done'
            self.stats.finished_wall = time.monotonic()
            self.done = True

    # --- reporting ----------------------------------------------------------------------

    def timing(self, last: int | None = None) -> dict:
        """Loop figures so far (the fields of loop_report.json).

        ``last``: percentiles of the last samples only (the periodic diagnostics).
        """
        s, rate = self.stats, self.cfg.rate_hz
        wall = s.wall_time()
        out = {
            'mode': self.cfg.mode, 'rate_hz': rate, 'steps': self.n,
            'sim_time': self.n * (1.0 / rate), 'wall_time': wall,
            'steps_per_wall_s': self.n / wall if wall > 0 else float('nan'),
            'loop_delay_us': s.delay_us(last),
            'rejected_commands': s.rejected, 'accepted_commands': s.commands,
            'bad_wire': s.bad_wire, 'retransmits': s.retransmits,
            'polled_samples': s.polled, 'polled_max_age_s': s.polled_age,
            'watchdog_trips': s.watchdog_trips, 'state': self.state,
            'pantograph': self.pantograph.name, 'run_id': self.cfg.run_id,
            'scheduling': s.scheduling, 'final': self.final,
        }
        out.update(self.graph.values())
        out.update(self.loop.timing(last))
        out['readers'] = {'wire/excitation': self.wire_loss.as_dict()}
        return out

    def _publish_diagnostics(self) -> None:
        tm = self.timing(last=DIAG_SAMPLES)
        s = self.stats
        # Overruns since the previous report: WARN above 1 % of the period's ticks.
        period_ticks, period_overruns = s.overruns_since_last()
        overrunning = period_ticks > 0 and period_overruns > 0.01 * period_ticks
        self.graph.check()
        found = self.graph.level()
        if self.stale:
            level, text = ERROR, self.loop.stale_text()
        elif found is not None:
            gv = self.graph.values()
            level, text = found, gv['foreign'] or gv['wrong_type']
        elif self.state in ('waiting', 'handshake'):
            level, text = WARN, f'{self.state}: loop not closed yet'
        elif s.rejected or s.bad_wire or overrunning:
            level, text = WARN, (f'{s.rejected} commands refused, {s.bad_wire} bad wire '
                                 f'states, {period_overruns} overruns in the last '
                                 f'{period_ticks} ticks')
        else:
            level, text = OK, f'{self.state}, t={self.n * (1.0 / self.cfg.rate_hz):.3f} s'
        values = {k: v for k, v in tm.items() if not isinstance(v, dict)}
        for key in ('jitter_us', 'loop_delay_us'):
            for q, v in tm.get(key, {}).items():
                values[f'{key[:-3]}_{q}_us'] = v
        values.update(self.wire_loss.values())
        values['command_n'] = self.command
        if self.wire is not None:
            values['wire_stamp_s'] = self.wire[0] / 1e9
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'loop'), level, text, values,
                             hardware_id=self.pantograph.name)]
        self.pub_diag.publish(msg)

    def finish(self, interrupted: bool) -> None:
        """Stop the loop, wait for acknowledgements, report the loop timing."""
        self.loop.stop()
        if self.stats.finished_wall is None:
            self.stats.finished_wall = time.monotonic()
        self.loop.flush()
        self.final = True
        self._publish_diagnostics()
        # The monitor judges the run on these final values: make sure they arrive.
        self.pub_diag.wait_for_all_acked(Duration(seconds=1.0))
        tm = self.timing()
        tm['interrupted'] = interrupted
        d = tm['loop_delay_us']
        self.get_logger().info(
            f'{tm["steps"]} steps ({tm["sim_time"]:.3f} s simulated) in '
            f'{tm["wall_time"]:.3f} s{self.loop.summary(tm)}; loop delay p50 '
            f'{d["p50"]:.0f} us p99 {d["p99"]:.0f} us; {self.stats.rejected} commands '
            f'refused, {self.stats.watchdog_trips} watchdog trips')
        if self.cfg.report_path:
            write_report(self, self.cfg.report_path, tm, 'loop report')


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros pantograph_sim``."""
    # The queued callbacks are served before finishing: the answer to the last step
    # may come after the last tick (a wire state counted missed otherwise).
    return run_node(PantographSim, args, drain_on_stop=True)


if __name__ == '__main__':
    import sys
    sys.exit(main())
