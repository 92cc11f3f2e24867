"""virtual_rig: the rig hardware, simulated, speaking the ros2_control side of rig_bridge.

Runs :class:`panto_ros.physics.rig.plant.VirtualRig` (any pantograph config pressing on
a wire segment of mass m, moved by an actuator with delay, second-order dynamics and
stroke and velocity saturation; a load cell with offset, noise and low-pass) and
speaks exactly the hardware contract of ``panto_ros.nodes.common`` (section "rig
hardware side"):

- subscribes ``rig/actuator/command`` (std_msgs/Float64MultiArray, data[0] = segment
  height command in m, as forward_command_controller takes it; data[1], if sent, its
  velocity in m/s: a trajectory point the actuator interpolates to over the period);
- publishes ``rig/actuator/state`` (sensor_msgs/JointState, the joint ``joint``,
  position m and velocity m/s, as joint_state_broadcaster does; with ``echo_command``,
  the default, also the joint ``<joint>/command``: the command applied over the period
  the sample ends, as a hardware interface that exports its command as a state
  interface broadcasts it) and ``rig/load_cell``
  (geometry_msgs/WrenchStamped, force.z in N, as force_torque_sensor_broadcaster does),
  both stamped with the rig's sample time (s since it started) and in that order;
  with an accelerometer in the rig config also ``rig/segment/imu`` (sensor_msgs/Imu,
  linear_acceleration.z: the segment's specific force, m/s^2), before the load cell.

Modes: ``realtime`` ticks at ``rate_hz`` on absolute monotonic deadlines; at each
tick the driver reads the newest command that had arrived by its deadline, which acts
from that tick's time on (as a ros2_control cycle writes it), never before it arrived.
While its process is not scheduled, by default a backlog of more than
``max_lag_ticks`` is dropped, so the rig's time pauses; with ``time_runs_on`` its time
runs on as a real rig's does: the plant is integrated over the missed ticks on the
last command and only the newest sample goes out, which is what a ros2_control loop
does after an overrun (controller_manager skips the missed cycles: no read, no
broadcast for them; the next cycle reads the hardware as it is now). ``lockstep``
advances one period per command received and answers it, so a
lockstep loop is deterministic and equals the batch rig loop. The rig starts parked:
segment at the rig config's park height, the pantograph raised against its stop below
it.

Faults (``fault``, ``fault_at_s``, ``fault_from``, ``fault_value``; read-only, see
:class:`panto_ros.physics.rig.plant.FaultInjector`): the rig plays a stale or NaN load
cell, a stuck actuator, a flipped sign, a dropped state, a drifting offset, a burst or
a stall of its publishing, or a stalled driver (``freeze``: no sample sent and no
command read, the actuator on the last one). The truth no sensor gives goes out on ``rig/truth``
(sensor_msgs/JointState, every sample, stamped like the others, whatever the fault):
joint ``joint`` with the true segment position, velocity and, as effort, the true
contact force between panhead and segment (N, pressing positive); joint ``panhead``
with the panhead height and velocity (the same force as effort). ``report_path`` gets
at exit the fault as played and the true figures (largest contact force and when, how
long it stayed over the force limit, the segment's final position);
``truth_record_path`` the whole true force and segment, sample by sample.
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from panto_ros.config import ConfigError, load_pantograph, load_rig
from panto_ros.nodes.common import (
    COMMAND_QOS,
    DIAGNOSTICS_QOS,
    OK,
    WARN,
    PantoNode,
    echo_joint,
    run_node,
    status,
    status_name,
    step_ns,
    stream_qos,
    to_stamp,
    write_report,
)
from panto_ros.nodes.loops import AbsoluteSleeper, YoungCollector, freeze_heap
from panto_ros.nodes.params import VIRTUAL_RIG, declare
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.plant import (
    CONTACT_N,
    Fault,
    FaultInjector,
    G,
    Truth,
    VirtualRig,
    perturbed_pantograph,
    stage_factors,
    wrong_rig,
)

#: What ``fault_at_s`` counts from, in the start-up log.
SINCE_WORDS = {'start': 'rig start', 'approach': 'start of the approach',
               'contact': 'first contact'}


class VirtualRigNode(PantoNode):
    """The simulated rig hardware."""

    def __init__(self):
        super().__init__('virtual_rig')
        self.cfg = cfg = declare(self, VIRTUAL_RIG)
        self.mode = cfg.mode
        self.rate = cfg.rate_hz
        self.dt = 1.0 / self.rate
        self.priority = cfg.realtime_priority
        #: The rig config as the bridge is told it; ``rig_config`` is the rig simulated.
        self.told = load_rig(cfg.rig)
        self.rig_config = wrong_rig(self.told, **self._overrides(cfg))
        pantograph = self._pantograph(cfg)
        self.rig = VirtualRig(pantograph, self.rig_config, self.dt, substeps=cfg.substeps,
                              seed=cfg.seed, contact=PenaltyContact(cfg.contact_stiffness),
                              gravity=cfg.gravity)
        self.fault = Fault(cfg.fault, cfg.fault_at_s, cfg.fault_value, cfg.fault_from)
        self.injector = FaultInjector(self.fault)
        self.truth = Truth(self.rig_config.limits.force_max)
        self._stop_at = None  # monotonic time of the stop request (wind_down)
        self._parked_at = None  # since when the segment is at rest at park (wind_down)
        self._frozen = None  # the command a stalled driver holds (the 'freeze' fault)
        self._wall = {}  # wall time (time.time) of the first contact and the fault's onset
        self.truth.add(self.rig.reset(self.rig_config.park))
        self._record = [] if cfg.truth_record_path else None  # (n, true force, true z)
        self._create_streams(cfg)
        self._state = JointState()
        self._state.header.frame_id = 'rig_base'
        self._state.name = [cfg.joint, echo_joint(cfg.joint)] if cfg.echo_command \
            else [cfg.joint]
        # sample index -> the command applied over the period it ends (the echo), kept
        # until the sample goes out (a burst fault withholds samples for a while)
        self._applied: dict[int, tuple] = {}
        self._cell = WrenchStamped()
        self._cell.header.frame_id = cfg.frame_id
        self.command = (self.rig_config.park, None)  # (position, velocity or None)
        # Realtime: the commands as they arrived, (monotonic ns, command), and the one
        # the driver read at its last tick, which acts over the period being integrated.
        self._inbox = collections.deque(maxlen=64)
        self._in_force = self.command
        self.commands = 0
        self.refused = 0
        self.steps = 0
        self.slips = 0  # realtime: backlogs dropped (the rig's time paused)
        self.missed = 0  # realtime with time_runs_on: ticks integrated but not published
        self.max_late_ms = 0.0  # realtime: the latest wake-up of the tick thread
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        freeze_heap()
        #: Realtime: no automatic collection (one in the executor thread would hold the
        #: tick thread off the GIL); the tick thread collects in its slack.
        self.gc = YoungCollector()
        if self.mode == 'realtime':
            self.gc.start()
            self._thread = threading.Thread(target=self._tick_loop, name='rig', daemon=True)
            self._thread.start()
        self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics)
        a = self.rig_config.actuator
        self.get_logger().info(
            f'{self.mode} at {self.rate:g} Hz: rig {self.rig_config.name!r} (actuator delay '
            f'{a.delay * 1e3:g} ms, {a.natural_hz:g} Hz, damping {a.damping:g}; segment '
            f'{self.rig_config.segment_mass:g} kg), pantograph {pantograph.name!r}, parked at '
            f'{self.rig_config.park * 1e3:.0f} mm'
            + ("; the rig's time runs on" if cfg.time_runs_on and self.mode == 'realtime'
               else ''))
        for line in self._wrong_rig_lines(pantograph):
            self.get_logger().warning(line)
        if self.fault.kind:
            f = self.fault
            value = f', value {f.value:g}' if f.value else ''
            self.get_logger().warning(
                f'fault {f.kind!r} ({self.injector.report()["description"]}) from '
                f'{f.at_s:g} s after the {SINCE_WORDS[f.since]}'
                f'{value}')

    def _pantograph(self, cfg):
        """Return the pantograph on the rig: the config's, perturbed by the factors."""
        pantograph = load_pantograph(cfg.pantograph)
        self.factors = stage_factors(
            pantograph, (cfg.head_mass_factor, cfg.head_stiffness_factor,
                         cfg.head_damping_factor),
            (cfg.frame_mass_factor, cfg.frame_stiffness_factor, cfg.frame_damping_factor))
        if self.factors:
            try:
                pantograph = perturbed_pantograph(pantograph, self.factors)
            except ValueError as exc:
                raise ConfigError(f'virtual_rig: pantograph {cfg.pantograph!r}: {exc}') from None
        if cfg.speed_kmh > 0:
            pantograph.set_speed(cfg.speed_kmh / 3.6)
        return pantograph

    def _create_streams(self, cfg) -> None:
        """Create the hardware's publishers (state, load cell, IMU, truth), its command input."""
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
        self.pub_truth = None
        if cfg.publish_truth:
            self.pub_truth = self.create_publisher(JointState, 'rig/truth', qos)
            self._truth = JointState()
            self._truth.header.frame_id = 'rig_base'
            self._truth.name = [cfg.joint, 'panhead']
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        self.sub_cmd = self.create_subscription(Float64MultiArray, 'rig/actuator/command',
                                                self._on_command, COMMAND_QOS)

    @staticmethod
    def _overrides(cfg) -> dict:
        """Return the actuator and segment values replacing the rig config's (-1: kept)."""
        pairs = (('delay', cfg.actuator_delay_s), ('natural_hz', cfg.actuator_natural_hz),
                 ('damping', cfg.actuator_damping), ('segment_mass', cfg.segment_mass_kg))
        return {k: v for k, v in pairs if v != -1.0}

    def _wrong_rig_lines(self, pantograph) -> list[str]:
        """Say how the simulated rig differs from what its configs say (none: [])."""
        out = []
        told, sim = self.told, self.rig_config
        diffs = [f'{name} {a:g} -> {b:g} {unit}' for name, a, b, unit in (
            ('delay', told.actuator.delay * 1e3, sim.actuator.delay * 1e3, 'ms'),
            ('natural frequency', told.actuator.natural_hz, sim.actuator.natural_hz, 'Hz'),
            ('damping', told.actuator.damping, sim.actuator.damping, ''),
            ('segment mass', told.segment_mass, sim.segment_mass, 'kg')) if a != b]
        if diffs:
            out.append(f'the simulated rig is not the rig config {told.name!r}: '
                       + ', '.join(diffs))
        if self.factors:
            out.append(f'the simulated pantograph is {pantograph.name!r} off from its config '
                       f'{self.cfg.pantograph!r}: '
                       + ', '.join(f'{k} x{v:g}' for k, v in self.factors.items()))
        return out

    def wrong_rig(self) -> dict:
        """Return what the simulated rig is, against the configs it was given."""
        a = self.rig_config.actuator
        return {'rig_config': self.told.name, 'pantograph_config': self.cfg.pantograph,
                'actuator_delay_s': a.delay, 'actuator_natural_hz': a.natural_hz,
                'actuator_damping': a.damping, 'segment_mass_kg': self.rig_config.segment_mass,
                'overrides': self._overrides(self.cfg), 'pantograph_factors': self.factors}

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.activity += 1
        if len(msg.data) < 1 or not all(math.isfinite(x) for x in msg.data[:2]):
            # Hardware would take it and the bridge's envelope sees the result; the
            # virtual rig keeps its last command and counts the refusal instead.
            self.refused += 1
            self.get_logger().warning(f'refused actuator command {list(msg.data)!r}',
                                      throttle_duration_sec=1.0)
            if self.mode == 'lockstep':
                self._step()
            return
        self.commands += 1
        # data[1], when sent, is the velocity of a position-velocity command: the
        # actuator interpolates to the point rather than holding data[0].
        self.command = (float(msg.data[0]), float(msg.data[1]) if len(msg.data) > 1 else None)
        if self.mode == 'lockstep':
            self._step()
        else:
            self._inbox.append((time.monotonic_ns(), self.command))

    def _newest_by(self, deadline: int | None):
        """Return the newest command that had arrived by ``deadline`` (monotonic ns).

        None: no new one since the last read (the driver keeps the one in force).
        """
        inbox = self._inbox
        got = None
        while inbox and (deadline is None or inbox[0][0] <= deadline):
            got = inbox.popleft()[1]
        return got

    def _step(self, publish: bool = True, deadline: int | None = None) -> None:
        """Advance the plant one period; publish what the (faulty) rig sends of it.

        ``publish`` False: a tick the rig's driver missed (its time ran on), integrated
        but not sent. The truth goes out either way. ``deadline`` (realtime): the
        tick's, monotonic ns; the period integrated now, the one ending at it, runs on
        the command read at the previous tick, and the command read now (the newest
        that had arrived by the deadline) acts from this tick's time on. A command
        applied from the start of the period it is integrated over would act up to a
        period before it arrived (issue 22: the bridge answered a sample 0.7 ms after
        the rig sent it and 91 % of its commands acted from that sample's time, 1 ms
        before the bridge, rightly, dated them).
        """
        injector = self.injector
        with self._lock:
            self.rig.stuck = injector.stuck
            if self.mode == 'lockstep':
                # Lockstep: the command answering a sample acts from it (the batch loop).
                self._read(self.rig.t + self.dt, None)
            applied = self._in_force
            s = self.rig.step(*applied)
            if self.cfg.echo_command:
                self._applied[s.n] = applied
                self._applied.pop(s.n - 8192, None)
            if self.mode != 'lockstep':
                self._read(self.rig.t + self.dt, deadline)
            self.steps += 1
            out = injector.process(s) if publish else ()
            self.truth.add(s, injector.began is not None)
            if self._record is not None:
                self._record.append((s.n, s.contact_force, s.z))
            if len(self._wall) < 2:
                # Wall times, so a fault lines up with the other nodes' logs and trips.
                if injector.began is not None:
                    self._wall.setdefault('began_wall_time', time.time())
                if s.contact_force > CONTACT_N:
                    self._wall.setdefault('first_contact_wall_time', time.time())
        for o in out:
            self._publish(o)
        if self.pub_truth is not None:
            tr = self._truth
            tr.header.stamp = to_stamp(step_ns(s.n, self.rate))
            tr.position = [s.z, s.head_z]
            tr.velocity = [s.v, s.head_v]
            tr.effort = [s.contact_force, s.contact_force]
            self.pub_truth.publish(tr)

    def _read(self, period_end: float, deadline: int | None) -> None:
        """Read a command, as the driver does, for the period ending at ``period_end``."""
        newest = self._newest_by(deadline) if self.mode != 'lockstep' else self.command
        if self.injector.holds_command(period_end):
            # A stalled driver (the 'freeze' fault) passes on no new command; it takes
            # the newest when it resumes.
            if newest is not None:
                self._frozen = newest
            return
        if self._frozen is not None:
            newest = newest if newest is not None else self._frozen
            self._frozen = None
        if newest is not None:
            self._in_force = newest

    def _publish(self, o) -> None:
        s = o.sample
        stamp = to_stamp(step_ns(s.n, self.rate))
        if o.state:
            st = self._state
            st.header.stamp = stamp
            if self.cfg.echo_command:
                u, uv = self._applied.get(s.n, (math.nan, None))
                st.position = [s.z, u]
                st.velocity = [s.v, 0.0 if uv is None else uv]
            else:
                st.position = [s.z]
                st.velocity = [s.v]
            self.pub_state.publish(st)
        if self.pub_imu is not None and o.imu:
            imu = self._imu
            imu.header.stamp = stamp
            # Specific force, as an accelerometer reads it (raw, or conditioned as the cell).
            imu.linear_acceleration.z = float(s.accelerometer + G)
            self.pub_imu.publish(imu)
        if o.load_cell is not None:
            c = self._cell
            c.header.stamp = stamp
            c.wrench.force.z = float(o.load_cell)
            self.pub_cell.publish(c)

    def _collect(self, next_deadline: int) -> None:
        if next_deadline - time.monotonic_ns() > 300_000:  # a young collection fits
            self.gc.collect()

    def _tick_loop(self) -> None:
        sleeper = AbsoluteSleeper()
        if self.priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            except (OSError, AttributeError) as exc:
                self.get_logger().warning(f'SCHED_FIFO refused ({exc})')
        period = 1e9 / self.rate
        runs_on = self.cfg.time_runs_on
        t0 = time.monotonic_ns()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + int(round(k * period))
            sleeper.until(deadline)
            late = time.monotonic_ns() - deadline
            if late > self.max_late_ms * 1e6:
                self.max_late_ms = late / 1e6
            if runs_on:
                # Woken after later deadlines too: those ticks happened on the hardware
                # (its time runs on, on the last command) but nobody read them.
                behind = int(late // period)
                for i in range(behind):
                    self._step(publish=False, deadline=deadline + int(round(i * period)))
                k += behind
                self.missed += behind
                self._step(deadline=t0 + int(round(k * period)))
                self._collect(deadline + int(period))
                continue
            self._step(deadline=deadline)
            self._collect(deadline + int(period))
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
        level = WARN if self.refused or self.fault.kind else OK
        values = {'steps': self.steps, 'commands': self.commands, 'refused': self.refused,
                  'slips': self.slips, 'missed_ticks': self.missed,
                  'max_late_ms': self.max_late_ms,
                  'segment_z_m': s.z, 'contact_force_n': s.contact_force,
                  'saturated_substeps': self.rig.actuator.saturated}
        if self.fault.kind:
            values.update(fault=self.fault.kind, fault_onset_s=self.injector.onset,
                          fault_began_s=self.injector.began)
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'rig'), level,
                             f'{self.steps} samples, segment at {s.z * 1e3:.1f} mm, contact '
                             f'force {s.contact_force:.1f} N', values,
                             hardware_id=self.rig_config.name)]
        self.pub_diag.publish(msg)

    def report(self) -> dict:
        """Return the fault as played and the truth of the run."""
        with self._lock:
            truth = self.truth.report()
            fault = {**self.injector.report(), **self._wall}
        limits = self.rig_config.limits
        force_max = truth['max_contact_force_n']
        return {'node': 'virtual_rig', 'run_id': self.cfg.run_id, 'rig': self.rig_config.name,
                'simulated': self.wrong_rig(),
                'mode': self.mode, 'rate_hz': self.rate, 'time_runs_on': self.cfg.time_runs_on,
                'steps': self.steps, 'commands': self.commands, 'refused': self.refused,
                'slips': self.slips, 'missed_ticks': self.missed,
                'max_late_ms': self.max_late_ms, 'gc': self.gc.as_dict(), 'fault': fault,
                'truth': truth,
                'park_m': self.rig_config.park, 'force_limit_n': limits.force_max,
                'velocity_limit_mps': limits.velocity,
                'force_within_limit': force_max is None or force_max <= limits.force_max}

    #: After a stop request, the rig runs on at most this long for its bridge to park it.
    WIND_DOWN_S = 12.0

    def wind_down(self) -> bool:
        """Return whether to go on after SIGINT or SIGTERM (run_node): until parked.

        Hardware stays powered when its computer's processes stop: ``ros2 launch`` stops
        every node at once, and a rig that vanished with them would leave the bridge's
        park unmeasured. Runs on while the segment is not at rest at park and its
        contact force zero, then as long as its bridge reads the load cell again there
        (twice ``tare_samples`` periods and 0.5 s, as the bridge waits), at most
        WIND_DOWN_S in all.
        """
        now = time.monotonic()
        if self._stop_at is None:
            self._stop_at = now
        if now - self._stop_at >= self.WIND_DOWN_S or self.sub_cmd.get_publisher_count() == 0:
            return False  # no bridge left to park the segment (panto run stops it first)
        last = self.truth.last
        rig = self.rig_config
        at_park = last is None or (abs(last.z - rig.park) <= rig.limits.park_tolerance
                                   and abs(last.v) < 1e-3 and last.contact_force <= 0.0)
        if not at_park:
            self._parked_at = None
            return True
        if self._parked_at is None:
            self._parked_at = now
        return now - self._parked_at < 2.0 * rig.tare_samples / self.rate + 0.5

    def finish(self, interrupted: bool) -> None:
        """Stop the tick thread; log the truth and write the report."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        rep = self.report()
        rep['interrupted'] = interrupted
        t = rep['truth']
        if t['final_segment_z_m'] is not None:
            self.get_logger().info(
                f'truth: largest contact force {t["max_contact_force_n"]:.1f} N at '
                f't={t["max_contact_force_t_s"]:.3f} s (limit {rep["force_limit_n"]:g} N); '
                f'segment at {t["final_segment_z_m"] * 1e3:.1f} mm at the end (park '
                f'{rep["park_m"] * 1e3:.0f} mm), contact force '
                f'{t["final_contact_force_n"]:.1f} N')
        if t['over_force_limit_count']:
            self.get_logger().error(
                f'truth: the contact force went over the {rep["force_limit_n"]:g} N limit '
                f'{t["over_force_limit_count"]} time(s), the longest for '
                f'{t["over_force_limit_longest_s"] * 1e3:.0f} ms')
        if self.cfg.report_path:
            write_report(self, self.cfg.report_path, rep, 'virtual_rig report')
        if self._record is not None:
            import numpy as np
            with self._lock:
                np.save(self.cfg.truth_record_path, np.array(self._record, dtype=float))


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros virtual_rig``."""
    return run_node(VirtualRigNode, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
