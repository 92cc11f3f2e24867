"""The position-velocity command over real DDS: rig_bridge sends it, virtual_rig follows it."""

from __future__ import annotations

from geometry_msgs.msg import WrenchStamped
import numpy as np
from std_msgs.msg import Float64MultiArray

from panto_ros.nodes.common import COMMAND_QOS, LOCKSTEP_QOS

from .test_rig import QUICK, Recorder, V, procs, rig_file  # noqa: F401  (procs: fixture)


def test_lockstep_velocity_feed_forward_reaches_virtual_rig(domain, probe, procs,  # noqa: F811
                                                            tmp_path):
    # actuator.command_interface: position_velocity. The bridge's commands carry the
    # shaped command's rate in data[1]; virtual_rig interpolates to each point, so the
    # lockstep run equals the batch loop with the same interface, and differs from the
    # one with held commands (virtual_rig did not ignore data[1]).
    from panto_ros.config import load_catenary, load_pantograph, load_rig
    from panto_ros.physics.rig import loop
    rig = rig_file(tmp_path, **QUICK, **{'load_cell.noise_rms': 0.0,
                                         'actuator.command_interface': 'position_velocity'})
    steps = 300
    forces = Recorder(probe, WrenchStamped, 'contact_force', LOCKSTEP_QOS)
    commands = Recorder(probe, Float64MultiArray, 'rig/actuator/command', COMMAND_QOS)
    procs('virtual_rig', f'rig:={rig}', 'mode:=lockstep')
    procs('catenary', 'catenary:=simple', 'speed_kmh:=250.0', 'mode:=lockstep',
          f'speed_ramp_m:={load_rig(rig).speed_ramp}')
    bridge, out = procs('rig_bridge', f'rig:={rig}', 'mode:=lockstep', 'autostart:=true',
                        f'duration_s:={steps / 1000}', 'exit_when_parked:=true')
    bridge.wait(timeout=120)
    assert bridge.returncode == 0, out.text()
    data = [list(m.data) for m in commands.items]
    assert data and all(len(d) == 2 for d in data), data[:3]
    u = np.array([d[0] for d in data])
    rate = np.array([d[1] for d in data])
    # data[1] is the rate of data[0], one command a period (1 kHz in lockstep); the
    # shaper restarts at rest at configure and at t0, where the relation skips a beat.
    same = np.abs(rate[1:] - np.diff(u) * 1000.0) < 1e-9
    assert same.mean() > 0.99, np.flatnonzero(~same)
    assert np.max(np.abs(rate)) > 0.01  # the approach and the loop move the segment
    got = {m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec: m.wrench.force.z
           for m in forces.items}
    node_forces = np.array([got[round(n * 1e6)] for n in range(1, steps + 1)])
    batch = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'),
                         load_rig(rig), speed=V, steps=steps)
    assert np.max(np.abs(node_forces - batch['force'])) < 1e-9 * 120.0
    held = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'),
                        load_rig(rig).with_actuator(command_interface='position'), speed=V,
                        steps=steps)
    assert np.max(np.abs(held['force'] - node_forces)) > 1e-3
