"""Fault injection over real DDS (issue 11): verdicts you can trust, one run per domain.

Each test disturbs a real ``panto run`` (or a node) and checks what the user is told:
a frozen catenary makes the verdict degraded and the exit code 4; the live report and
``panto analyze`` of the bag agree; a second run on the domain is refused (exit 6); a
publisher of the wrong type, or one from outside the run, raises a diagnostic naming
topic, type and node; a bag that cannot be written is one error and exit 5, and the
partial bag is still read. Waits are on conditions (wait_until), never fixed sleeps;
the 2 s freeze and the 0.3 s between two starts are the faults themselves.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
import resource
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
import yaml

from panto_ros.analysis.analyze import Options, analyze_bag
from panto_ros.run import domain as run_domain
from panto_ros.run import exits

from .conftest import ROOT, Output, Probe, panto, wait_until
from .test_realtime import _child

pytestmark = pytest.mark.slow

FIGURES = ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'samples')


def _report(bag: Path) -> dict:
    return json.loads((bag / 'quality_report.json').read_text())


def _own(reasons: list[str]) -> list[str]:
    """Keep the reasons from the loop and line figures (not a listener's sample counts)."""
    return [r for r in reasons if not r.startswith(('quality_monitor:', 'bag:', 'recorder:'))]


def _same_analysis(rep: dict, res) -> None:
    """Assert that the monitor's final analysis equals panto analyze's on the bag."""
    ana = rep['analysis']
    assert ana['window'] == list(res.report.window)
    assert ana['filter'] == res.info['filter']
    for key in FIGURES:
        assert math.isclose(ana[key], getattr(res.report, key), rel_tol=1e-9,
                            abs_tol=1e-9), key
    assert [c['passed'] for c in ana['checks']] == [c['passed'] for c in res.checks]


def test_frozen_catenary_realtime_is_degraded(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'realtime', '--duration', '8', '--bag', str(bag))
    out = Output(proc)
    try:
        out.wait_for('loop closed', 90)
        pid = wait_until(lambda: _child(proc.pid, 'panto_ros.nodes.catenary'), 5,
                         'the catenary process')
        os.kill(pid, signal.SIGSTOP)
        frozen = time.monotonic()
        try:
            out.wait_for('wire/excitation stale', 10)  # the watchdog saw it
            wait_until(lambda: time.monotonic() - frozen >= 2.0, 5, 'a 2 s freeze')
        finally:
            os.kill(pid, signal.SIGCONT)
        assert proc.wait(timeout=120) == exits.EXIT_DEGRADED, out.text()
    finally:
        proc.kill()
    out.join()
    rep = _report(bag)
    loop = json.loads((bag / 'loop_report.json').read_text())
    assert loop['watchdog_trips'] >= 1 and loop['final'] is True
    assert rep['degraded'] is True and rep['verdict'] == 'degraded'
    assert rep['passed'] is False
    assert any(r.startswith('watchdog tripped') for r in rep['reasons']), rep['reasons']
    assert 'verdict: DEGRADED' in out.text()
    assert f'exit {exits.EXIT_DEGRADED}' in out.text()
    assert rep['run_id'] and rep['run_id'] == loop['run_id']
    # panto analyze of the same bag: the same window, filter and verdict, the same
    # reasons from the loop and the line (which it reads from the recorded diagnostics).
    res = analyze_bag(bag, Options(plots=False))
    assert res.info['verdict'] == 'degraded' and res.info['passed'] is False
    assert _own(res.info['reasons']) == _own(rep['reasons'])
    assert rep['analysis']['window'] == list(res.report.window)
    assert rep['analysis']['filter'] == res.info['filter']
    assert res.info['run_id'] == rep['run_id']


def test_lockstep_live_report_equals_analyze(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'lockstep', '--duration', '4', '--bag', str(bag),
                 '--quiet')
    out = Output(proc)
    assert proc.wait(timeout=240) == 0, out.text()
    out.join()
    rep = _report(bag)
    res = analyze_bag(bag, Options(plots=False))
    assert rep['verdict'] == res.info['verdict'] == 'passed'
    assert rep['reasons'] == res.info['reasons'] == []
    assert rep['counts']['contact_force'] == res.info['samples_total'] == 4001
    _same_analysis(rep, res)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['custom_data']['run_id'] == rep['run_id']
    assert res.info['runs']['run_ids'] == [rep['run_id']]  # the line geometry's
    assert rep['run_id'] == json.loads((bag / 'loop_report.json').read_text())['run_id']


def test_realtime_live_report_and_analyze_agree(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'realtime', '--duration', '5', '--bag', str(bag),
                 '--quiet', '--allow-degraded')
    out = Output(proc)
    assert proc.wait(timeout=120) == 0, out.text()  # degraded or not: allowed
    out.join()
    rep = _report(bag)
    res = analyze_bag(bag, Options(plots=False))
    assert rep['analysis']['window'] == list(res.report.window)
    assert rep['analysis']['filter'] == res.info['filter']
    assert _own(rep['reasons']) == _own(res.info['reasons'])
    if rep['degraded']:
        assert 'allowed by --allow-degraded' in out.text()
    if rep['counts']['contact_force'] == res.info['samples_total'] and \
            rep['counts']['train/odometry'] == res.info['odometry_samples']:
        # The monitor and the recorder got the same samples: the same figures, verdict.
        _same_analysis(rep, res)
        assert rep['verdict'] == res.info['verdict']
    else:  # a best-effort listener lost samples: that loss is a reason on its side
        assert rep['degraded'] or res.info['degraded']


def test_domain_lock_is_exclusive(domain):
    first = run_domain.DomainLock(domain, 'a')
    try:
        with pytest.raises(run_domain.DomainBusy, match=f'ROS_DOMAIN_ID={domain + 1}'):
            run_domain.DomainLock(domain, 'b')
    finally:
        first.release()
    run_domain.DomainLock(domain, 'c').release()  # released: free again


def test_second_run_on_the_domain_is_refused(domain, tmp_path):
    a = panto('run', '--mode', 'lockstep', '--duration', '8', '--bag',
              str(tmp_path / 'a'), '--quiet')
    out_a = Output(a)
    started = time.monotonic()
    wait_until(lambda: time.monotonic() - started >= 0.3, 2, '0.3 s between the starts')
    b = panto('run', '--mode', 'lockstep', '--duration', '8', '--bag',
              str(tmp_path / 'b'), '--quiet')
    out_b = Output(b)
    try:
        refused = wait_until(lambda: next((p for p in (a, b) if p.poll() is not None),
                                          None), 120, 'one run to be refused')
        assert refused.returncode == exits.EXIT_DOMAIN_BUSY, out_a.text() + out_b.text()
        other, text = (b, out_a) if refused is a else (a, out_b)
        text = text.text()
        assert f'ROS domain {domain} already carries a panto_ros run' in text
        assert f'ROS_DOMAIN_ID={domain + 1}' in text
        assert not (tmp_path / ('a' if refused is a else 'b')).exists()
        assert other.poll() is None  # the first run goes on
        other.send_signal(signal.SIGINT)
        assert other.wait(timeout=60) == exits.EXIT_SIGINT
    finally:
        a.kill()
        b.kill()


def _diagnostics(probe, seen: list):
    probe.node.create_subscription(DiagnosticArray, '/diagnostics',
                                   lambda m: seen.extend(m.status), 50)


def test_wrong_type_publisher_raises_a_warning(domain):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
    sim = subprocess.Popen([sys.executable, '-m', 'panto_ros.nodes.pantograph_sim',
                            '--ros-args', '-p', 'diagnostics_period_s:=0.2'], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Probe(domain, 'wrong_typer')
    seen: list = []
    try:
        _diagnostics(probe, seen)
        pub = probe.node.create_publisher(String, 'actuator/command', 10)

        def warned():
            pub.publish(String(data='lift 80 N'))
            return next((s for s in seen if s.name == 'pantograph_sim: loop'
                         and '/actuator/command' in s.message
                         and 'std_msgs/msg/String' in s.message
                         and 'wrong_typer' in s.message), None)
        st = wait_until(warned, 60, lambda: f'a WARN naming topic, type and node; '
                        f'got {[s.message for s in seen[-3:]]}', proc=sim)
        assert st.level == DiagnosticStatus.WARN
    finally:
        probe.close()
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=20)
        finally:
            sim.kill()


def test_foreign_publisher_is_refused_and_degrades(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'lockstep', '--duration', '6', '--bag', str(bag))
    out = Output(proc)
    probe = Probe(domain, 'intruder')
    try:
        out.wait_for('loop closed', 90)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pub = probe.node.create_publisher(WrenchStamped, 'contact_force', qos)
        msg = WrenchStamped()
        msg.wrench.force.z = 5000.0  # another run's t0 would restart the line

        def refused():
            pub.publish(msg)
            return next((ln for ln in out.lines if '[catenary]' in ln and
                         'foreign publisher node /intruder' in ln), None)
        wait_until(refused, 30, 'the catenary naming the foreign publisher', proc=proc)
        out.wait_for('refused', 30)
        assert proc.wait(timeout=240) == exits.EXIT_DEGRADED, out.text()
    finally:
        probe.close()
        proc.kill()
    out.join()
    rep = _report(bag)
    assert rep['degraded'] and not rep['passed']
    assert any('/contact_force: foreign publisher node /intruder' in r
               for r in rep['reasons']), rep['reasons']
    assert not any('restarts of the line' in r for r in rep['reasons']), rep['reasons']
    assert 'Traceback' not in out.text()


def _fsize_limit(limit: int):
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_bag_write_failures_exit_5_without_tracebacks(domain, tmp_path):
    proc = panto('run', '--mode', 'lockstep', '--duration', '2', '--bag',
                 '/proc/panto_ros_bag')
    out = Output(proc)
    assert proc.wait(timeout=120) == exits.EXIT_WRITE_FAILED, out.text()
    out.join()
    text = out.text()
    assert 'Traceback' not in text
    assert '[recorder] [ERROR] recorder: cannot write the bag: /proc/panto_ros_bag' in text

    # A file-size limit standing in for a full disk: the bag stops mid-run.
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'lockstep', '--duration', '8', '--bag', str(bag),
                 preexec_fn=_fsize_limit(400 * 1024))
    out = Output(proc)
    assert proc.wait(timeout=240) == exits.EXIT_WRITE_FAILED, out.text()
    out.join()
    text = out.text()
    assert 'Traceback' not in text
    errors = [ln for ln in out.lines if '[recorder]' in ln and '[ERROR]' in ln]
    assert len(errors) == 1 and 'File too large' in errors[0], errors
    res = analyze_bag(bag, Options(plots=False))  # the partial bag is read
    assert res.info['samples_total'] > 0
    assert res.info['recovered'] is True
    assert res.info['degraded'] is True
    assert any('the recorder stopped writing' in r and 'File too large' in r
               for r in res.info['reasons']), res.info['reasons']


def test_network_probe_and_twin_nodes(domain):
    """Find a panto_ros node already on the domain: the probe and the twin diagnostic.

    Both on this host only (LOCALHOST discovery): the --network probe finds the node,
    and a node of the run reports its twin.
    """
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
    cat = subprocess.Popen([sys.executable, '-m', 'panto_ros.nodes.catenary', '--ros-args',
                            '-p', 'diagnostics_period_s:=0.2'], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Probe(domain, 'catenary')  # a second node of the catenary's name
    seen: list = []
    try:
        _diagnostics(probe, seen)
        st = wait_until(lambda: next((s for s in seen if s.name == 'catenary: line'
                                      and '2 nodes named /catenary' in s.message), None),
                        60, lambda: f'the twin reported; got {[s.message for s in seen[-2:]]}',
                        proc=cat)
        assert st.level == DiagnosticStatus.ERROR
        assert 'another panto_ros run' in st.message
        found = run_domain.probe_domain(domain, seconds=10.0)
        assert '/catenary' in found
    finally:
        probe.close()
        cat.send_signal(signal.SIGINT)
        try:
            cat.wait(timeout=20)
        finally:
            cat.kill()
