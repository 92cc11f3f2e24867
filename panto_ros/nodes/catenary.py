"""catenary: the contact line and the train, closing the loop around the pantograph.

Runs the configured catenary model (any in the registry, chosen by config name) as
``CatenarySide`` of panto_ros.physics.simulation, the object the batch simulator uses.
Subscribes ``contact_force``; publishes ``wire/excitation``, ``train/odometry``,
``line/geometry`` and ``line/markers`` (latched) and ``/diagnostics``. Topics, messages
and QoS: docs/hil_protocol.md; parameters: ``params.CATENARY``.

The line is driven by the force samples' stamps, never by its own clock, so it is the
same node in both modes:
- a sample stamped t0 (= 0) starts (or restarts) the line under that static force and
  answers with the wire at t0;
- a sample stamped t_n, n > the line's step, advances the line to t_n under that force
  (n - step ticks: a realtime sample lost on the way is bridged by holding the newer
  force over the gap, counted as ``gaps``), then publishes the wire state (which closes
  the loop) and the odometry at t_n;
- a sample with the stamp the line already has is a re-send (the pantograph did not
  get the answer): the same wire state goes out again; an older stamp is ignored.

Until the ``wait_for`` conditions hold (e.g. the monitor and the recorder matched on
train/odometry), the t0 sample is held back and answered once they do. The line
refuses to run past its end: the sample is refused, /diagnostics goes to ERROR.

When no sample has come for ``POLL_IDLE_S``, the contact_force reader is polled
(``take_pending``): a sample the executor was never woken for is answered there
(counted as ``polled``) instead of leaving the pantograph waiting.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
import math
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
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
    PantoNode,
    conditions_met,
    every,
    parse_wait_for,
    run_node,
    stamp_ns,
    status,
    step_ns,
    step_of,
    stream_qos,
    take_pending,
    to_stamp,
)
from panto_ros.nodes.params import CATENARY, declare, on_set
from panto_ros.physics.simulation import CatenarySide

#: Poll the contact_force reader when no sample came for this long (s, wall).
POLL_IDLE_S = 0.04


def geometry_json(line: CatenarySide, rate_hz: float) -> dict:
    """Return the static line description published on ``line/geometry``."""
    geo = line.catenary.geometry()
    supports = [float(s) for s in geo.supports]
    spans = [b - a for a, b in zip(supports, supports[1:]) if b > a]
    window = line.catenary.evaluation_window()
    return {
        'catenary': line.catenary.name, 'length': float(line.catenary.length),
        'nominal_height': float(geo.nominal_height),
        'span': float(sorted(spans)[len(spans) // 2]) if spans else None,
        'supports': supports, 'droppers': [float(d) for d in geo.droppers],
        'evaluation_window': [float(w) for w in window] if window else None,
        'speed': line.speed, 'start_position': line.x0, 'rate_hz': rate_hz,
    }


def markers(geo: dict, frame_id: str) -> MarkerArray:
    """Supports and droppers as RViz markers (x along the track, z up, metres)."""
    out = MarkerArray()
    h = geo['nominal_height']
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
    end_refused: int = 0  # steps past the end of the line refused
    restarts: int = 0  # t0 samples after the start
    polled: int = 0  # samples taken by the idle poll, not by the executor


class CatenaryNode(PantoNode):
    """The configured line under a train at constant speed."""

    def __init__(self):
        super().__init__('catenary')
        self.cfg = cfg = declare(self, CATENARY)
        catenary = load_catenary(cfg.catenary)
        if cfg.start_position >= catenary.length:
            raise ValueError(f'start_position {cfg.start_position:g} m is beyond the end of '
                             f'the line ({catenary.length:g} m)')
        self.line = CatenarySide(catenary, cfg.speed_kmh / 3.6, 1.0 / cfg.rate_hz,
                                 cfg.start_position, cfg.speed_ramp_m)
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
        self._create_io()
        self.add_on_set_parameters_callback(on_set(
            CATENARY, lambda: dataclasses.asdict(self.cfg), self._apply))
        self.create_timer(POLL_IDLE_S / 2, self._check_pending)
        self._diag_timer = self.create_timer(cfg.diagnostics_period_s,
                                             self._publish_diagnostics)
        self.get_logger().info(
            f'{cfg.mode}: line {catenary.name!r} ({catenary.length:g} m) at '
            f'{cfg.speed_kmh:g} km/h from {cfg.start_position:g} m, {cfg.rate_hz:g} Hz')

    def _create_io(self) -> None:
        qos = stream_qos(self.cfg.mode)
        self.pub_wire = self.create_publisher(JointState, 'wire/excitation', qos)
        self.pub_odom = self.create_publisher(Odometry, 'train/odometry', qos)
        self.pub_geo = self.create_publisher(String, 'line/geometry', LATCHED_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'line/markers', LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        self.sub_force = self.create_subscription(WrenchStamped, 'contact_force',
                                                  self._on_force, qos)
        self.geometry = geometry_json(self.line, self.cfg.rate_hz)
        self.pub_geo.publish(String(data=json.dumps(self.geometry)))
        self.pub_markers.publish(markers(self.geometry, self.cfg.frame_id))
        self._wire = JointState(name=[WIRE_JOINT], position=[0.0], velocity=[0.0],
                                effort=[0.0])
        self._wire.header.frame_id = self.cfg.frame_id
        self._odom = Odometry()
        self._odom.header.frame_id = self.cfg.frame_id
        self._odom.child_frame_id = 'contact_point'
        self._odom.pose.pose.orientation.w = 1.0

    def _apply(self, name: str, value) -> None:
        """Take a run-time parameter change (validated by params.on_set)."""
        self.cfg = dataclasses.replace(self.cfg, **{name: value})
        if name == 'diagnostics_period_s':
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(value, self._publish_diagnostics)

    def _conditions_met(self) -> bool:
        return conditions_met(self, self.conditions,
                              (self.pub_wire, self.pub_odom, self.pub_geo))

    def idle(self) -> None:
        """Check from run_node's loop when the timer is overdue."""
        if CatenaryNode._check_pending.overdue(self):
            self._check_pending()

    @every(POLL_IDLE_S / 2)
    def _check_pending(self) -> None:
        if self.pending is not None and self._conditions_met():
            msg, self.pending = self.pending, None
            self._on_force(msg)
        if self.started and time.monotonic() - self.last_sample_wall > POLL_IDLE_S:
            # Idle: a sample may sit in the reader without an executor event (see
            # common.take_pending); the pantograph would wait for its answer for ever.
            got, age = take_pending(self.sub_force, self._on_force)
            if got:
                self.stats.polled += got
                self.get_logger().warning(
                    f'took {got} contact_force sample(s) the executor had not delivered, '
                    f'{age * 1e3:.0f} ms in the reader ({self.stats.polled} so far)',
                    throttle_duration_sec=1.0)

    def _on_force(self, msg: WrenchStamped) -> None:
        self.activity += 1
        self.last_sample_wall = time.monotonic()
        f = msg.wrench.force.z
        t = stamp_ns(msg.header.stamp)
        if not math.isfinite(f):
            self.stats.bad += 1
            self.get_logger().error(f'non-finite contact force {f!r} at t={t / 1e9:.6f} s: '
                                    'ignored', throttle_duration_sec=1.0)
            return
        n = step_of(t, self.cfg.rate_hz)
        line = self.line
        if n == 0:
            if not self._conditions_met():
                self.pending = msg
                return
            if self.started and line.n == 0:
                self.stats.duplicates += 1  # a re-sent t0 sample: the same answer again
                self._publish_wire(0, *line.catenary.wire(), self.force)
                return
            if self.started:
                self.stats.restarts += 1
                self.get_logger().warning('contact_force at t0 again: line restarted')
            self.force = f
            z, v = line.start(f)
            self.started = True
            self._publish_wire(0, z, v, f)
            return
        if not self.started:
            self.stats.old += 1
            return
        if n == line.n:
            self.stats.duplicates += 1
            self._publish(n)
            return
        if n < line.n:
            self.stats.old += 1
            return
        last = line.position_at(n)
        if last > line.catenary.length + 1e-9:
            self.stats.end_refused += 1
            self.get_logger().error(
                f'step {n} would take the train to {last:.3f} m, past the end of the line '
                f'({line.catenary.length:g} m): refused', throttle_duration_sec=1.0)
            return
        self.stats.gaps += n - line.n - 1
        self.force = f
        while line.n < n:
            z, v = line.advance(f)
        self.stats.samples += 1
        self._publish(n)

    def _publish(self, n: int) -> None:
        # The wire state first: it closes the loop; the odometry is off the critical path.
        z, v = self.line.catenary.wire()
        self._publish_wire(n, z, v, self.force)
        odom = self._odom
        odom.header.stamp = self._wire.header.stamp
        odom.pose.pose.position.x = float(self.line.position)
        odom.twist.twist.linear.x = self.line.speed_now
        self.pub_odom.publish(odom)

    def _publish_wire(self, n: int, z: float, v: float, f: float) -> None:
        w = self._wire
        w.header.stamp = to_stamp(step_ns(n, self.cfg.rate_hz))
        w.position[0] = float(z)
        w.velocity[0] = float(v)
        w.effort[0] = float(f)
        self.pub_wire.publish(w)

    def _publish_diagnostics(self) -> None:
        line = self.line
        if self.stats.end_refused:
            level, text = ERROR, 'end of the line reached'
        elif self.stats.bad:
            level, text = ERROR, f'{self.stats.bad} non-finite forces refused'
        elif not self.started:
            level, text = WARN, 'waiting for the first contact_force'
        elif self.stats.gaps:
            level, text = WARN, f'{self.stats.gaps} steps bridged over lost samples'
        else:
            level, text = OK, f'x={line.position:.2f} m, t={line.time:.3f} s'
        st = self.stats
        values = {'step': line.n, 'time_s': line.time, 'position_m': line.position,
                  'speed_kmh': line.speed * 3.6, 'force_n': self.force,
                  'samples': st.samples, 'resent': st.duplicates, 'old': st.old,
                  'gaps': st.gaps, 'polled': st.polled, 'refused_nonfinite': st.bad,
                  'refused_end_of_line': st.end_refused, 'restarts': st.restarts}
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(f'{self.get_name()}: line', level, text, values,
                             hardware_id=line.catenary.name)]
        self.pub_diag.publish(msg)

    def finish(self, interrupted: bool) -> None:
        """Make sure the last states reached every reliable subscriber."""
        if self.cfg.mode == 'lockstep':
            for pub in (self.pub_odom, self.pub_wire):
                if not pub.wait_for_all_acked(Duration(seconds=5.0)):
                    self.get_logger().warning(f'{pub.topic_name}: not every subscriber '
                                              'acknowledged the last samples within 5 s')
        self._publish_diagnostics()
        self.get_logger().info(f'line at step {self.line.n} (t={self.line.time:.3f} s, '
                               f'x={self.line.position:.2f} m); {self.stats.duplicates} re-sent, '
                               f'{self.stats.gaps} bridged, {self.stats.polled} polled')


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros catenary``."""
    return run_node(CatenaryNode, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
