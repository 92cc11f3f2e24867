"""The first run passes (issue 18): no listener misses the start, every loss is named.

- The README's main command, run as written from a clean clone, exits 0 on a quiet
  machine; a cyclictest in the same test (before and after the run) and the loop's own
  jitter say whether the machine stalled, and a stall over 5 ms skips the test naming
  it.
- A monitor started late holds the loop's t0 (it is refused before t0), so it counts
  no sample lost; one that joins a running loop reports that it was not listening at
  the start, not a loss.
- The message-lost counts reach the report: a monitor that takes too slowly (a poll
  every 0.5 s against 3000 samples a second) has its history overwritten, and a frozen
  one loses samples in transport (the message-lost event); each is counted apart and
  named in the reasons.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest

from panto_ros.run.config import RunConfig
from panto_ros.run.plan import NodeSpec, plan_run
from panto_ros.run.processes import Launcher

from .conftest import ROOT, wait_until

#: A machine is stalling when a 1 kHz SCHED_FIFO cyclictest wakes this late (ms).
STALL_MS = 5.0


def cyclictest(seconds: float = 5.0) -> tuple[float, str]:
    """Run bench/bench_latency.py; return its max lateness (ms) and its summary line."""
    out = subprocess.run([sys.executable, str(ROOT / 'bench' / 'bench_latency.py'),
                          '--seconds', str(seconds)], capture_output=True, text=True,
                         check=True, timeout=seconds + 60).stdout
    line = out.splitlines()[0]
    return float(re.search(r'max ([0-9.]+) ms', line).group(1)), line


def _readme_command() -> str:
    """Return the README's first bash block: install and run the main job."""
    text = (ROOT / 'README.md').read_text()
    block = re.search(r'```bash\n(.*?)\n```', text, re.S).group(1)
    assert 'panto run' in block, block
    return block


@pytest.mark.slow
@pytest.mark.acceptance  # a venv install and a realtime run alone: 1-2 min
def test_the_readme_command_passes_from_a_clean_clone(domain, tmp_path):
    if shutil.which('git') is None or not (ROOT / '.git').exists():
        pytest.skip('not a git work tree: nothing to clone')
    clone = tmp_path / 'panto_ros'
    subprocess.run(['git', 'clone', '-q', str(ROOT), str(clone)], check=True, timeout=120)
    command = _readme_command()
    # The install part first (minutes), so that the cyclictest and the run are together.
    install, run = command.rsplit('&&', 1)
    assert run.strip() == 'panto run', command
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV')}
    subprocess.run(['bash', '-c', install], cwd=clone, env=env, check=True, timeout=1200,
                   stdout=subprocess.DEVNULL)
    before, before_line = cyclictest()
    proc = subprocess.run(['bash', '-c', f'. .venv/bin/activate && {run.strip()}'],
                          cwd=clone, env=env, capture_output=True, text=True, timeout=600)
    after, after_line = cyclictest()
    bags = sorted(clone.glob('panto_run_*'))
    loop = json.loads((bags[-1] / 'loop_report.json').read_text()) if bags else {}
    jitter_ms = (loop.get('jitter_us') or {}).get('max', 0.0) / 1e3
    if proc.returncode != 0:
        stall = max(before, after, jitter_ms)
        if stall > STALL_MS:
            path = bags[-1] / 'quality_report.json' if bags else None
            reasons = json.loads(path.read_text()).get('reasons') if path and \
                path.is_file() else None
            pytest.skip(f'the machine stalled: cyclictest max {before:.1f} ms before the '
                        f'run and {after:.1f} ms after, the loop woke up to '
                        f'{jitter_ms:.1f} ms late (> {STALL_MS:g} ms); exit '
                        f'{proc.returncode}, reasons {reasons}')
    assert proc.returncode == 0, (f'{before_line}\n{after_line}\nloop jitter max '
                                  f'{jitter_ms:.1f} ms\n{proc.stdout[-6000:]}'
                                  f'\n{proc.stderr[-3000:]}')
    report = json.loads((bags[-1] / 'quality_report.json').read_text())
    assert report['verdict'] == 'passed' and report['reasons'] == [], report['reasons']
    assert report['bag']['complete'] is True, report['bag']
    for node, streams in report['losses'].items():
        for topic, e in streams.items():
            assert e['missed'] == 0 and not e.get('before_start'), (node, topic, e)


def _started(proc, text: str) -> float | None:
    """Return the wall time (s, its ROS log line's) at which ``proc`` logged ``text``."""
    for line in list(proc.tail):
        if text in line:
            m = re.search(r'\[(\d+\.\d+)\]', line)
            return float(m.group(1)) if m else None
    return None


def _monitor_spec(plan, name: str, report: Path) -> NodeSpec:
    spec = next(n for n in plan.nodes if n.name == 'quality_monitor')
    params = dict(spec.parameters, report_path=str(report))
    path = report.with_suffix('.yaml')
    import yaml
    path.write_text(yaml.safe_dump({name: {'ros__parameters': params}}))
    return NodeSpec(name, spec.module, [spec.params_files[0], path], params, spec.env,
                    ['-r', f'__node:={name}'], 'quality_monitor')


def test_a_late_monitor_holds_t0_and_a_late_joiner_is_not_a_loss(domain, tmp_path):
    cfg = RunConfig(mode='realtime', duration=10.0, record=False, bag=str(tmp_path / 'bag'),
                    start_timeout=120.0)
    plan = plan_run(cfg, tmp_path / 'params')
    loop = Launcher([n for n in plan.nodes if n.name != 'quality_monitor'], echo=None)
    monitors = []
    try:
        loop.start()
        sim = loop.procs['pantograph_sim']
        wait_until(lambda: _started(sim, 'waiting for'), 60, 'pantograph_sim up',
                   proc=sim.proc)
        # Without the monitor the loop does not start: no t0 goes out. (A check that
        # nothing happens: a fixed time, several times what the start takes with one.)
        time.sleep(3.0)
        assert _started(sim, 'peers matched') is None, list(sim.tail)
        first = Launcher([plan.node('quality_monitor')], echo=None)
        monitors.append(first)
        first.start()
        mon = first.procs['quality_monitor']
        wait_until(lambda: _started(sim, 'loop closed'), 60, 'the loop closed',
                   proc=sim.proc)
        listening = _started(mon, 'subscribed line/geometry')
        assert listening is not None and listening <= _started(sim, 'peers matched'), \
            (list(mon.tail), list(sim.tail))
        # A second monitor joins the running loop.
        late = Launcher([_monitor_spec(plan, 'late_monitor', tmp_path / 'late.json')],
                        echo=None)
        monitors.append(late)
        late.start()
        joiner = late.procs['late_monitor']
        wait_until(lambda: _started(joiner, 'subscribed line/geometry'), 30,
                   lambda: f'the late monitor listening: {list(joiner.tail)}',
                   proc=joiner.proc)
        assert sim.returncode is None, 'the run ended before the late monitor listened'
        wait_until(lambda: sim.returncode is not None, 60, 'the end of the run')
        assert sim.returncode == 0, list(sim.tail)
        loop.stop(order=('catenary',))
        for m in monitors:
            m.stop()
    finally:
        for launcher in (loop, *monitors):
            for p in launcher.procs.values():
                p.signal(signal.SIGKILL)
    steps = json.loads(plan.loop_report_path.read_text())['steps']
    rep = json.loads(plan.report_path.read_text())
    force = rep['readers']['contact_force']
    # Held at t0, the first monitor took the run from its first sample.
    assert force['before_start'] == 0 and force['first_stamp_s'] == 0.0, force
    assert rep['counts']['contact_force'] == steps + 1, rep['counts']
    assert not [r for r in rep['reasons'] if 'quality_monitor' in r], rep['reasons']
    joined = json.loads((tmp_path / 'late.json').read_text())
    jforce = joined['readers']['contact_force']
    assert jforce['before_start'] > 0 and jforce['first_stamp_s'] > 0.0, jforce
    # What it missed before it listened is said so, and is not a loss of its reader.
    assert any('was not listening at the start' in r for r in joined['reasons']), \
        joined['reasons']
    assert not any('lost by its reader' in r for r in joined['reasons']), joined['reasons']


def test_message_lost_counts_reach_the_report(probe, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data

    from panto_ros.nodes.common import DIAGNOSTICS_QOS
    report = tmp_path / 'report.json'
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT),
                                                       os.environ.get('PYTHONPATH', '')]))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'panto_ros.nodes.quality_monitor', '--ros-args', '-p',
         'mode:=realtime', '-p', 'poll_period_s:=0.5', '-p', f'report_path:={report}',
         '-p', 'print_report:=false'], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    node = probe.node
    pub = node.create_publisher(WrenchStamped, 'contact_force', qos_profile_sensor_data)
    # An odometry writer too: the monitor says it listens once both readers matched.
    node.create_publisher(Odometry, 'train/odometry', qos_profile_sensor_data)
    diag = node.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
    values = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name == 'quality_monitor: current collection':
                values.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, DIAGNOSTICS_QOS)
    msg = WrenchStamped()
    msg.wrench.force.z = 100.0
    k = 0

    def send(n: int, per_5ms: int) -> None:
        nonlocal k
        for _ in range(n // per_5ms):
            for _ in range(per_5ms):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                        1_000_000_000)
                pub.publish(msg)
                k += 1
            time.sleep(0.005)
    try:
        # The monitor's readers matched our writers on their side: it listens.
        wait_until(lambda: values.get('listening') == 'True', 60,
                   lambda: f'the monitor listening: {values}', proc=proc)
        send(20, 5)
        wait_until(lambda: values.get('contact_force.taken') == '20', 30,
                   lambda: f'the first 20 samples taken: {values}', proc=proc)
        # Too slow a reader: 3000 samples a second, taken every 0.5 s from a history of
        # 1000, which overflows between two takes.
        send(6000, 15)
        # A frozen reader: the transport's queue (512 samples) overflows.
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            send(3000, 150)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        time.sleep(0.6)  # one poll of the thawed monitor
        send(100, 5)
        steps = k - 1
        st = DiagnosticStatus(name='pantograph_sim: loop', level=DiagnosticStatus.OK)
        st.values = [KeyValue(key=key, value=str(v)) for key, v in {
            'mode': 'realtime', 'steps': steps, 'ticks': steps, 'rate_hz': 1000.0,
            'final': True, 'scheduling': 'SCHED_FIFO 11'}.items()]
        out = DiagnosticArray(status=[st])
        diag.publish(out)
        wait_until(lambda: int(values.get('contact_force.lost') or 0) > 0, 30,
                   lambda: f'a message-lost count in /diagnostics: {values}', proc=proc)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    rep = json.loads(report.read_text())
    force = rep['readers']['contact_force']
    assert force['taken'] + force['missed'] == k, force  # every sample is accounted for
    assert force['before_start'] == 0, force
    assert force['lost'] > 0 and force['overwritten'] > 0, force
    assert force['missed'] == force['lost'] + force['overwritten'], force
    # A take found the history full (and took what came meanwhile).
    assert force['max_backlog'] >= force['depth'] == 1000, force
    reason = next(r for r in rep['reasons'] if 'contact_force samples lost by its reader'
                  in r)
    assert f'{force["missed"]} of {k} contact_force' in reason, reason
    assert f'{force["lost"]} lost in transport (message-lost event)' in reason, reason
    assert f'{force["overwritten"]} overwritten in its reader (keep-last depth 1000' \
        in reason, reason
