"""The rig nodes under the real ROS tools, as a user with a full ROS install runs them.

``ros2 run`` starts rig_bridge and virtual_rig; ``ros2 lifecycle`` reports and changes
the bridge's state (rig_bridge is a lifecycle node); ``ros2 param set`` cannot widen a
limit; ``ros2 launch ... rig:=virtual`` runs the whole loop to its end. The tools are
ros2cli, launch and launch_ros from shared/ros2-tools (its README); without them these
tests skip, saying so. Lockstep throughout: nothing here depends on the wall clock.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess

import pytest
import yaml

from panto_ros.bag import BagReader
from panto_ros.physics.rig.plant import G

from .conftest import ROOT, Output, wait_until
from .test_rig_start import bag_statuses, external_rig, needs_ros2, rig_yaml, ros2, stop


def finish(proc: subprocess.Popen, timeout: float = 120) -> str:
    """Wait for a ``ros2 ...`` call to end; return its output (stdout and stderr)."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        stop(proc)
    return out


def ros2_lifecycle(tmp_path, *args) -> str:
    """``ros2 lifecycle ... /rig_bridge``, asked again until its discovery finds the node.

    Without a daemon each call discovers the graph afresh within ``--spin-time``; on a
    busy machine that may miss a node that is up (the call then says only "Node not
    found" and does nothing).
    """
    def ask():
        out = finish(ros2(tmp_path, 'lifecycle', *args[:1], '--no-daemon', '--spin-time', '1',
                          '/rig_bridge', *args[1:]))
        return None if 'Node not found' in out else out.strip()
    return wait_until(ask, 60, f'ros2 lifecycle {args[0]} to find /rig_bridge')


@needs_ros2
def test_ros2_run_starts_the_rig_nodes_ros2_lifecycle_drives_and_param_is_refused(
        domain, probe, tmp_path):
    # ros2 run starts rig_bridge and virtual_rig (a rig user's step 1); the real ros2
    # lifecycle reports and changes the bridge's state; ros2 param cannot widen a limit.
    from std_msgs.msg import String

    from panto_ros.nodes.common import LATCHED_QOS
    got = []
    probe.node.create_subscription(String, 'rig/status', lambda m: got.append(m.data),
                                   LATCHED_QOS)
    rig = rig_yaml(tmp_path)
    bridge = ros2(tmp_path, 'run', 'panto_ros', 'rig_bridge', '--ros-args',
                  '--params-file', str(ROOT / 'config' / 'params' / 'rig_bridge.yaml'),
                  '-p', f'rig:={rig}', '-p', 'mode:=lockstep')
    out = Output(bridge)
    hardware = external_rig(tmp_path, rig)  # ros2 run panto_ros virtual_rig
    hw_out = Output(hardware)
    try:
        wait_until(lambda: got, 120, lambda: 'the latched rig/status:\n' + out.text(),
                   proc=bridge)
        status = json.loads(got[0])
        assert status['phase'] == 'unconfigured' and status['lifecycle'] == 'unconfigured'
        assert status['trip'] is None and 'node started' in status['message'], status
        out.wait_for('waiting for configure', 30)
        # Each ros2 call starts, discovers and spins for seconds: two at a time.
        widen = ros2(tmp_path, 'param', 'set', '--no-daemon', '--timeout', '30',
                     '/rig_bridge', 'limits.force_max', '1000.0')
        assert ros2_lifecycle(tmp_path, 'get') == 'unconfigured [1]'
        said = finish(widen)
        assert 'Setting parameter failed' in said and 'read-only' in said, said
        wait_until(lambda: probe.node.count_publishers('/rig/load_cell') >= 1, 120,
                   lambda: 'virtual_rig on rig/load_cell:\n' + hw_out.text(), proc=hardware)
        read = ros2(tmp_path, 'param', 'get', '--no-daemon', '--timeout', '30',
                    '/rig_bridge', 'limits.force_max')
        assert 'Transitioning successful' in ros2_lifecycle(tmp_path, 'set', 'configure')
        said = finish(read)
        assert said.strip() == 'Double value is: 350.0', said
        assert ros2_lifecycle(tmp_path, 'get') == 'inactive [2]'
        # The tare is virtual_rig's load cell at park: its offset, less the segment's
        # weight (0.5 N rms noise over 100 samples: 0.05 N).
        data = yaml.safe_load(Path(rig).read_text())

        def tared():
            last = json.loads(got[-1])
            return last if last['tare_n'] is not None else None
        last = wait_until(tared, 60, lambda: f'the tare on rig/status: {got[-1:]}',
                          proc=bridge)
        expected = data['load_cell']['offset'] - data['segment']['mass'] * G
        assert last['tare_n'] == pytest.approx(expected, abs=0.25), last
        assert last['phase'] == 'inactive' and last['trip'] is None, last
    finally:
        code = stop(bridge)
        hw_code = stop(hardware)
        out.join()
        hw_out.join()
    assert code == 0, out.text()
    assert hw_code == 0, hw_out.text()


@needs_ros2
def test_ros2_launch_with_the_shipped_virtual_rig_completes_with_the_bag(domain, tmp_path):
    # rig:=virtual (the shipped name, as a user without a rig types it) in lockstep: the
    # launch starts virtual_rig, the loop closes, runs 0.5 s, parks and exits 0.
    bag = tmp_path / 'bag'
    run = ros2(tmp_path, 'launch', 'panto_ros', 'panto_ros.launch.py', 'rig:=virtual',
               'mode:=lockstep', 'catenary:=simple', 'duration:=0.5', f'bag:={bag}')
    out = Output(run)
    try:
        code = run.wait(timeout=240)
    finally:
        stop(run)
        out.join()
    text = out.text()
    assert code == 0, text
    assert '[panto_ros.launch] exit 0 (as panto run): finished' in text, text
    for node in ('virtual_rig', 'rig_bridge', 'catenary', 'quality_monitor', 'recorder'):
        assert any(f'[INFO] [{node}-' in ln and 'process has finished cleanly' in ln
                   for ln in out.lines), (node, text)
    rep = json.loads((bag / 'rig_report.json').read_text())
    assert rep['rig'] == 'virtual' and rep['mode'] == 'lockstep', rep
    assert rep['loop_steps'] == 500 and rep['run_complete'] and not rep['tripped'], rep
    assert rep['parked'] and rep['actuator'] == 'parked', rep
    with BagReader(bag) as r:
        topics = r.topics()
    assert topics['/contact_force'][1] == 501 and topics['/wire/excitation'][1] == 501
    statuses = bag_statuses(bag)
    assert statuses[-1]['phase'] == 'inactive' and statuses[-1]['trip'] is None, statuses[-1]
