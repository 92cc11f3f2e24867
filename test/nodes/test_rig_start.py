"""A rig started where rig users are; a trip ends each way with panto run's code.

``ros2 launch ... sim:=false`` and ``panto run --hardware external``; the records of a
trip (printed report, rig_report.json, the bag's rig/status, panto analyze) agree.
``ros2 run``, ``ros2 lifecycle`` and ``ros2 param`` on the rig nodes, and a whole
``ros2 launch`` with the virtual rig: test_ros2_tools.py.

The ROS tools are the real ones (ros2cli and launch from shared/ros2-tools); these tests
skip, saying so, where they are not installed. "External hardware" is virtual_rig
started by the test itself, as a rig's drivers would be.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys

import pytest
import yaml

from panto_ros import cli
from panto_ros.bag import BagReader
from panto_ros.physics.params import ConfigError
from panto_ros.run import exits
from panto_ros.run.config import RunConfig, check_run_config
from panto_ros.run.outcome import conclude
from panto_ros.run.plan import RIG_FINISHER, plan_run

from .conftest import ROOT, Output, panto, wait_until
from .test_rig_run import rig_yaml


def _ros2() -> str | None:
    path = Path(sys.executable).parent / 'ros2'
    return str(path) if path.exists() else shutil.which('ros2')


def _missing_tools() -> str | None:
    if _ros2() is None:
        return ('ros2 (ros2cli, launch) is not installed: pip install --no-deps '
                'shared/ros2-tools/*.whl (see its README)')
    exe = Path(sys.prefix) / 'lib' / 'panto_ros' / 'rig_bridge'
    if not exe.is_file():
        return f'no {exe}: ros2 run and launch_ros run the installed executables (pip install .)'
    return None


needs_ros2 = pytest.mark.skipif(_missing_tools() is not None, reason=_missing_tools() or '')


def _start(tmp_path, argv: list[str], **kw) -> subprocess.Popen:
    """Start ``argv`` in its own session (stdout+stderr piped), this prefix on ament's path."""
    env = dict(os.environ)
    paths = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *paths])
    env['ROS_LOG_DIR'] = str(tmp_path / 'ros_log')
    env['PYTHONUNBUFFERED'] = '1'
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, **kw)


def ros2(tmp_path, *args, **kw) -> subprocess.Popen:
    """Start the real ``ros2 ...``."""
    return _start(tmp_path, [_ros2(), *args], **kw)


def external_rig(tmp_path, rig: str, mode: str = 'lockstep') -> subprocess.Popen:
    """Start the rig's "own drivers": virtual_rig outside the run.

    By ``ros2 run`` where ros2cli is installed, else by the executable it would run
    (``<prefix>/lib/panto_ros/virtual_rig``, as installed by pip).
    """
    args = ['--ros-args',
            '--params-file', str(ROOT / 'config' / 'params' / 'virtual_rig.yaml'),
            '-p', f'mode:={mode}', '-p', f'rig:={rig}', '-p', 'speed_kmh:=250.0',
            '-p', 'pantograph:=en50318_reference']
    if _ros2() is not None:
        return ros2(tmp_path, 'run', 'panto_ros', 'virtual_rig', *args)
    exe = Path(sys.prefix) / 'lib' / 'panto_ros' / 'virtual_rig'
    if not exe.is_file():
        pytest.skip(f'no ros2 and no {exe}: install the package (pip install .)')
    return _start(tmp_path, [str(exe), *args])


def stop(proc: subprocess.Popen, timeout: float = 30) -> int:
    """SIGINT the process group, then SIGKILL if it does not end."""
    def group(sig):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass  # the leader was reaped between poll and kill: the group is gone
    if proc.poll() is None:
        group(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            group(signal.SIGKILL)
            proc.wait(10)
    return proc.returncode


def estop_via_ros2(tmp_path) -> str:
    """Press the e-stop with the real ``ros2 service call``; return its output."""
    call = ros2(tmp_path, 'service', 'call', '/rig/estop', 'std_srvs/srv/Trigger')
    out, _ = call.communicate(timeout=120)
    assert call.returncode == 0, out
    return out


def bag_statuses(bag: Path) -> list[dict]:
    with BagReader(bag) as r:
        dec = r.decoder('/rig/status')
        return [json.loads(dec(data).data) for _, _, _, data in r.messages('/rig/status')]


def analyze_json(bag: Path, capsys) -> tuple[int, dict]:
    capsys.readouterr()
    rc = cli.main(['analyze', str(bag), '--json', '--no-progress'])
    return rc, json.loads(capsys.readouterr().out)


def check_records_agree(bag: Path, capsys, code: str) -> dict:
    """Check one trip everywhere: rig_report.json, rig/status, quality report, analyze."""
    rep = json.loads((bag / 'rig_report.json').read_text())
    assert rep['tripped'] and rep['trips'], rep
    reported = {k: v for k, v in rep['trips'][0].items() if k != 'wall_time'}
    assert reported['code'] == code, reported
    trips = [s['trip'] for s in bag_statuses(bag) if s.get('trip')]
    assert trips, 'no trip on rig/status in the bag'
    assert trips[0] == reported  # the bag and the rig report agree
    quality = json.loads((bag / 'quality_report.json').read_text())
    assert quality['verdict'] == 'tripped' and quality['passed'] is False, quality
    assert quality['rig']['trip'] == reported
    rc, doc = analyze_json(bag, capsys)
    assert doc['verdict'] == 'tripped' and doc['rig']['trip'] == reported, doc
    not_parked = doc['rig']['park'] == 'not parked'
    assert rc == (7 if not_parked else 4)
    return reported


# --- the plan ----------------------------------------------------------------------------

def test_plan_with_external_hardware(tmp_path):
    cfg = RunConfig(rig='virtual', hardware='external', duration=2.0,
                    bag=str(tmp_path / 'bag'))
    plan = plan_run(cfg, tmp_path / 'params')
    assert [s.name for s in plan.nodes] == ['recorder', 'quality_monitor', 'catenary',
                                           'rig_bridge']
    assert plan.hardware == 'external'
    assert plan.hardware_topics == ('/rig/load_cell', '/rig/actuator/state')
    assert plan.finishers == (RIG_FINISHER,)
    assert any('--hardware external' in n for n in plan.notes)
    virtual = plan_run(RunConfig(rig='virtual', duration=2.0, bag=str(tmp_path / 'b2')),
                       tmp_path / 'p2')
    assert 'virtual_rig' in [s.name for s in virtual.nodes] and virtual.hardware == 'virtual'
    with pytest.raises(ConfigError, match='needs --rig'):
        plan_run(RunConfig(hardware='external', duration=1.0, bag=str(tmp_path / 'b3')),
                 tmp_path / 'p3')
    with pytest.raises(ConfigError, match='hardware must be one of virtual, external'):
        check_run_config(RunConfig(rig='virtual', hardware='simulated'))
    with pytest.raises(ConfigError, match="node 'virtual_rig' is not part"):
        plan_run(RunConfig(rig='virtual', hardware='external', duration=1.0,
                           bag=str(tmp_path / 'b4'), params={'virtual_rig': {'seed': 3}}),
                 tmp_path / 'p4')


def test_exit_codes_of_a_tripped_rig(tmp_path):
    """rig_bridge's 3 and 7 are panto run's (conclude), with their messages."""
    plan = plan_run(RunConfig(rig='virtual', duration=1.0, bag=str(tmp_path / 'bag'),
                              record=False), tmp_path / 'params')
    assert exits.EXIT_NOT_PARKED == 7 and exits.RIG_EXITS == {3: 3, 7: 7}
    plan.rig_report_path.parent.mkdir(parents=True)
    trip = {'code': 'stale', 'reason': 'load cell sample is 30.0 ms old', 't': 1.0}
    plan.rig_report_path.write_text(json.dumps({'trips': [trip], 'tripped': True}))
    for status, code, text in (
            (3, 3, 'the rig tripped (stale: load cell sample is 30.0 ms old); the rig parked'),
            (7, 7, 'the rig tripped and NOT parked: actuator position unknown (stale: load '
                   'cell sample is 30.0 ms old)')):
        said = []
        end = conclude(plan, exits.Outcome.TRIPPED, 'rig_bridge', status,
                       {'rig_bridge': status, 'catenary': 0}, said.append)
        assert end.code == code and said == [text], said
        assert end.rig_report['trips'] == [trip]


# --- ros2 launch against external hardware ------------------------------------------------

@needs_ros2
@pytest.mark.slow
@pytest.mark.acceptance  # ros2 launch in realtime, 30-60 s: out of CI's 15 minutes
def test_launch_with_external_hardware_trips_with_panto_runs_code(domain, tmp_path, capsys):
    rig = rig_yaml(tmp_path)
    bag = tmp_path / 'bag'
    run = ros2(tmp_path, 'launch', 'panto_ros', 'panto_ros.launch.py', f'rig:={rig}',
               'sim:=false', 'mode:=lockstep', 'catenary:=simple', 'duration:=60.0',
               f'bag:={bag}')
    out = Output(run)
    hardware = None
    try:
        out.wait_for('rig_bridge waits for the rig hardware', 120)
        hardware = external_rig(tmp_path, rig)
        out.wait_for('loop closed', 240)
        assert 'tripped: ' in estop_via_ros2(tmp_path)
        code = run.wait(timeout=180)
    finally:
        stop(run)
        if hardware is not None:
            stop(hardware)
        out.join()
    text = out.text()
    # The launch started no virtual_rig: the test's own was the hardware.
    assert not any('[virtual_rig-' in ln for ln in out.lines), text
    assert code == exits.EXIT_TRIPPED, text  # 3, as panto run (test below)
    assert ('[panto_ros.launch] exit 3 (as panto run): the rig tripped (estop: e-stop '
            'requested on rig/estop)') in text
    assert 'rig TRIPPED (estop)' in text and 'verdict: TRIPPED' in text
    check_records_agree(bag, capsys, 'estop')


# --- panto run ---------------------------------------------------------------------------

def _lockstep_rig_run(tmp_path):
    """Start a 60 s lockstep ``panto run --rig`` on the test rig; its bag, process, output."""
    bag = tmp_path / 'bag'
    proc = panto('run', '--rig', rig_yaml(tmp_path), '--mode', 'lockstep', '--catenary',
                 'simple', '--duration', '60', '--bag', str(bag))
    return bag, proc, Output(proc)


@pytest.mark.slow
def test_panto_run_estop_exits_3_and_its_records_agree(domain, probe, tmp_path, capsys):
    from std_srvs.srv import Trigger
    bag, proc, out = _lockstep_rig_run(tmp_path)
    try:
        out.wait_for('loop closed', 240)
        client = probe.node.create_client(Trigger, 'rig/estop')
        assert client.wait_for_service(timeout_sec=30)
        answer = client.call_async(Trigger.Request())
        wait_until(answer.done, 30, 'the e-stop answer')
        assert answer.result().success, answer.result().message
        proc.wait(timeout=180)
    finally:
        stop(proc)
        out.join()
    text = out.text()
    assert proc.returncode == exits.EXIT_TRIPPED, text
    assert 'panto run: the rig tripped (estop: e-stop requested on rig/estop)' in text
    assert 'rig TRIPPED (estop)' in text and 'verdict: TRIPPED' in text
    check_records_agree(bag, capsys, 'estop')


@pytest.mark.slow
def test_panto_run_interrupted_in_the_loop_parks_first_and_exits_130(domain, tmp_path):
    # Ctrl-C of panto run: rig_bridge is stopped first and parks before it exits (stopped
    # at once, it left the segment pressing the pantograph where the signal came).
    bag, proc, out = _lockstep_rig_run(tmp_path)
    try:
        out.wait_for('loop closed', 240)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    finally:
        stop(proc)
        out.join()
    text = out.text()
    assert proc.returncode == exits.EXIT_SIGINT, text
    assert 'stop requested in phase running: parking first' in text, text
    rep = json.loads((bag / 'rig_report.json').read_text())
    truth = json.loads((bag / 'rig_truth.json').read_text())['truth']
    assert rep['interrupted'] and not rep['tripped'] and rep['exit_code'] == 0, rep
    assert rep['parked'], rep  # measured
    park = yaml.safe_load(open(rig_yaml(tmp_path)))['ramps']['park']
    assert truth['final_segment_z_m'] == pytest.approx(park, abs=1e-3)
    assert truth['final_contact_force_n'] == 0.0


@pytest.mark.slow
def test_panto_run_with_external_hardware_completes(domain, tmp_path):
    rig = rig_yaml(tmp_path)
    bag = tmp_path / 'bag'
    proc = panto('run', '--rig', rig, '--hardware', 'external', '--mode', 'lockstep',
                 '--catenary', 'simple', '--duration', '0.5', '--bag', str(bag))
    out = Output(proc)
    hardware = None
    try:
        out.wait_for('rig_bridge waits for the rig hardware', 120)
        hardware = external_rig(tmp_path, rig)
        proc.wait(timeout=300)
    finally:
        stop(proc)
        if hardware is not None:
            stop(hardware)
        out.join()
    text = out.text()
    assert proc.returncode == 0, text
    assert 'rig hardware found: /rig/load_cell (1 publisher(s)), /rig/actuator/state' in text
    assert not any(ln.startswith('[virtual_rig]') for ln in out.lines), text
    rep = json.loads((bag / 'rig_report.json').read_text())
    assert rep['loop_steps'] == 500 and rep['run_complete'] and not rep['tripped'], rep
    with BagReader(bag) as r:
        assert r.topics()['/contact_force'][1] >= 501


@pytest.mark.slow
def test_panto_run_without_hardware_waits_names_it_and_stops_on_sigint(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--rig', rig_yaml(tmp_path), '--hardware', 'external', '--mode',
                 'lockstep', '--catenary', 'simple', '--duration', '0.5', '--bag', str(bag))
    out = Output(proc)
    try:
        line = out.wait_for('waiting for the rig hardware: no publisher on', 180)
        assert '/rig/load_cell, /rig/actuator/state' in line, line
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        out.join()
    text = out.text()
    assert proc.returncode == exits.EXIT_SIGINT, text
    assert 'interrupted (SIGINT); nodes stopped' in text
    assert (bag / 'metadata.yaml').is_file(), text
    statuses = bag_statuses(bag)  # a valid bag: every message readable
    assert statuses and all(s['trip'] is None for s in statuses), statuses
    assert statuses[0]['phase'] == 'unconfigured'
    with BagReader(bag) as r:
        assert r.topics()['/contact_force'][1] == 0  # the loop never closed


@needs_ros2
@pytest.mark.slow
@pytest.mark.acceptance  # ros2 launch in realtime, ~26 s: out of CI's 15 minutes
def test_launch_with_the_virtual_rig_interrupted_exits_130(domain, tmp_path):
    # sim:=true (the default) with rig:=FILE: the launch starts virtual_rig itself.
    bag = tmp_path / 'bag'
    run = ros2(tmp_path, 'launch', 'panto_ros', 'panto_ros.launch.py',
               f'rig:={rig_yaml(tmp_path)}', 'mode:=lockstep', 'catenary:=simple',
               'duration:=60.0', f'bag:={bag}')
    out = Output(run)
    try:
        out.wait_for('loop closed', 240)
        os.killpg(run.pid, signal.SIGINT)  # Ctrl-C in the terminal
        code = run.wait(timeout=120)
    finally:
        stop(run)
        out.join()
    text = out.text()
    assert any('[virtual_rig-' in ln and 'process started' in ln for ln in out.lines), text
    assert code == exits.EXIT_SIGINT, text  # as panto run
    assert '[panto_ros.launch] exit 130 (as panto run): interrupted (SIGINT)' in text
    assert (bag / 'metadata.yaml').is_file() and bag_statuses(bag)
    # Every node took the Ctrl-C at once: virtual_rig, as hardware would, ran on until
    # the bridge had parked it, measured.
    rep = json.loads((bag / 'rig_report.json').read_text())
    truth = json.loads((bag / 'rig_truth.json').read_text())['truth']
    assert rep['parked'] and rep['exit_code'] == 0, rep
    park = yaml.safe_load(open(rig_yaml(tmp_path)))['ramps']['park']
    assert truth['final_segment_z_m'] == pytest.approx(park, abs=1e-3), truth
