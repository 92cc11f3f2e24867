"""virtual_rig: the rig hardware, simulated, speaking the ros2_control side of rig_bridge.

Runs :class:`panto_ros.physics.rig.plant.VirtualRig` (any pantograph config pressing on
a wire segment of mass m, moved by an actuator with delay, second-order dynamics and
stroke and velocity saturation; a load cell with offset, noise and low-pass) and
speaks exactly the hardware contract of ``panto_ros.nodes.common`` (section "rig
hardware side"):

- subscribes ``rig/actuator/command`` (std_msgs/Float64MultiArray, data[0] = segment
  height command in m, as forward_command_controller takes it);
- publishes ``rig/actuator/state`` (sensor_msgs/JointState, one joint, position m and
  velocity m/s, as joint_state_broadcaster does) and ``rig/load_cell``
  (geometry_msgs/WrenchStamped, force.z in N, as force_torque_sensor_broadcaster does),
  both stamped with the rig's sample time (s since it started) and in that order;
  with an accelerometer in the rig config also ``rig/segment/imu`` (sensor_msgs/Imu,
  linear_acceleration.z: the segment's specific force, m/s^2), before the load cell.

Modes: ``realtime`` ticks at ``rate_hz`` on absolute monotonic deadlines with the
newest command (what hardware does; a backlog of more than ``max_lag_ticks`` is dropped,
so the rig's time pauses while its process is not scheduled); ``lockstep`` advances
one period per command received and answers it, so a lockstep loop is deterministic
and equals the batch rig loop. The rig starts parked: segment at the rig config's park height, the
pantograph raised against its stop below it.
"""

from __future__ import annotations

import math
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from panto_ros.config import load_pantograph
from panto_ros.nodes.common import (
    COMMAND_QOS,
    DIAGNOSTICS_QOS,
    OK,
    WARN,
    PantoNode,
    run_node,
    status,
    status_name,
    stream_qos,
    to_stamp,
)
from panto_ros.nodes.loops import AbsoluteSleeper, freeze_heap
from panto_ros.nodes.params import VIRTUAL_RIG, declare
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.config import load_rig
from panto_ros.physics.rig.plant import G, VirtualRig


class VirtualRigNode(PantoNode):
    """The simulated rig hardware."""

    def __init__(self):
        super().__init__('virtual_rig')
        self.cfg = cfg = declare(self, VIRTUAL_RIG)
        self.mode = cfg.mode
        self.rate = cfg.rate_hz
        self.dt = 1.0 / self.rate
        self.priority = cfg.realtime_priority
        self.rig_config = load_rig(cfg.rig)
        pantograph = load_pantograph(cfg.pantograph)
        if cfg.speed_kmh > 0:
            pantograph.set_speed(cfg.speed_kmh / 3.6)
        self.rig = VirtualRig(pantograph, self.rig_config, self.dt, substeps=cfg.substeps,
                              seed=cfg.seed, contact=PenaltyContact(cfg.contact_stiffness),
                              gravity=cfg.gravity)
        self.rig.reset(self.rig_config.park)
        qos = stream_qos(self.mode)
        self.pub_state = self.create_publisher(JointState, 'rig/actuator/state', qos)
        self.pub_cell = self.create_publisher(WrenchStamped, 'rig/load_cell', qos)
        self.pub_imu = None
        if self.rig_config.accelerometer:
            self.pub_imu = self.create_publisher(Imu, 'rig/segment/imu', qos)
            self._imu = Imu()
            self._imu.header.frame_id = cfg.joint
            # Only the vertical acceleration is measured (REP 145: -1 marks a field
            # not provided).
            self._imu.orientation_covariance[0] = -1.0
            self._imu.angular_velocity_covariance[0] = -1.0
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        self.sub_cmd = self.create_subscription(Float64MultiArray, 'rig/actuator/command',
                                                self._on_command, COMMAND_QOS)
        self._state = JointState()
        self._state.header.frame_id = 'rig_base'
        self._state.name = [cfg.joint]
        self._cell = WrenchStamped()
        self._cell.header.frame_id = cfg.frame_id
        self.command = self.rig_config.park
        self.commands = 0
        self.refused = 0
        self.steps = 0
        self.slips = 0  # realtime: backlogs dropped (the rig's time paused)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        freeze_heap()
        if self.mode == 'realtime':
            self._thread = threading.Thread(target=self._tick_loop, name='rig', daemon=True)
            self._thread.start()
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        a = self.rig_config.actuator
        self.get_logger().info(
            f'{self.mode} at {self.rate:g} Hz: rig {self.rig_config.name!r} (actuator delay '
            f'{a.delay * 1e3:g} ms, {a.natural_hz:g} Hz, damping {a.damping:g}; segment '
            f'{self.rig_config.segment_mass:g} kg), pantograph {pantograph.name!r}, parked at '
            f'{self.rig_config.park * 1e3:.0f} mm')

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.activity += 1
        if len(msg.data) < 1 or not math.isfinite(msg.data[0]):
            # Hardware would take it and the bridge's envelope sees the result; the
            # virtual rig keeps its last command and counts the refusal instead.
            self.refused += 1
            self.get_logger().warning(f'refused actuator command {list(msg.data)!r}',
                                      throttle_duration_sec=1.0)
            if self.mode == 'lockstep':
                self._step()
            return
        self.commands += 1
        self.command = float(msg.data[0])
        if self.mode == 'lockstep':
            self._step()

    def _step(self) -> None:
        with self._lock:
            s = self.rig.step(self.command)
            self.steps += 1
        stamp = to_stamp(int(round(self.steps * 1e9 / self.rate)))
        st = self._state
        st.header.stamp = stamp
        st.position = [s.z]
        st.velocity = [s.v]
        self.pub_state.publish(st)
        if self.pub_imu is not None:
            imu = self._imu
            imu.header.stamp = stamp
            imu.linear_acceleration.z = float(s.a + G)  # specific force: an accelerometer
            self.pub_imu.publish(imu)
        c = self._cell
        c.header.stamp = stamp
        c.wrench.force.z = float(s.load_cell)
        self.pub_cell.publish(c)

    def _tick_loop(self) -> None:
        sleeper = AbsoluteSleeper()
        if self.priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            except (OSError, AttributeError) as exc:
                self.get_logger().warning(f'SCHED_FIFO refused ({exc})')
        period = 1e9 / self.rate
        t0 = time.monotonic_ns()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + int(round(k * period))
            sleeper.until(deadline)
            self._step()
            late = time.monotonic_ns() - deadline
            if late > self.cfg.max_lag_ticks * period:
                # Behind by more than a few samples (the process was not scheduled):
                # drop the backlog, so the rig's own time pauses with it instead of
                # racing through samples on commands that are no longer answered
                # (a simulated rig may pause; the bridge's stale limit still watches).
                t0 += int(late // period) * int(period)
                self.slips += 1

    def _publish_diagnostics(self) -> None:
        s = self.rig.sample()
        level = WARN if self.refused else OK
        values = {'steps': self.steps, 'commands': self.commands, 'refused': self.refused,
                  'slips': self.slips,
                  'segment_z_m': s.z, 'contact_force_n': s.contact_force,
                  'saturated_substeps': self.rig.actuator.saturated}
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'rig'), level,
                             f'{self.steps} samples, segment at {s.z * 1e3:.1f} mm, contact '
                             f'force {s.contact_force:.1f} N', values,
                             hardware_id=self.rig_config.name)]
        self.pub_diag.publish(msg)

    def finish(self, interrupted: bool) -> None:
        """Stop the tick thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros virtual_rig``."""
    return run_node(VirtualRigNode, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
