"""Realtime runs, bad input, parameter refusal and faults, end to end over real DDS."""

import json
import math
import os
from pathlib import Path
import signal

import pytest

from panto_ros.nodes.common import COMMAND_QOS, DIAGNOSTICS_QOS
from panto_ros.run.config import RunConfig
from panto_ros.run.exits import Outcome
from panto_ros.run.outcome import run
from panto_ros.run.plan import plan_run
from panto_ros.run.processes import Launcher

from .conftest import Output, panto, wait_until


class Diagnostics:
    """The newest DiagnosticStatus per name, from the probe."""

    def __init__(self, probe):
        from diagnostic_msgs.msg import DiagnosticArray
        self.latest = {}
        self.history = []
        probe.node.create_subscription(DiagnosticArray, '/diagnostics', self._on,
                                       DIAGNOSTICS_QOS)

    def _on(self, msg):
        for s in msg.status:
            entry = {'level': s.level[0] if isinstance(s.level, bytes) else s.level,
                     'message': s.message, **{kv.key: kv.value for kv in s.values}}
            self.latest[s.name] = entry
            self.history.append((s.name, entry))

    def get(self, name):
        return self.latest.get(name)


def start_loop(tmp_path, **kw):
    # The bare Launcher, not run.outcome.run: these tests kill or freeze one node and watch
    # the others carry on, where run() would end the whole run at the first death.
    cfg = RunConfig(mode='realtime', duration=kw.pop('duration', 8.0), record=False,
                    bag=str(tmp_path / 'bag'), start_timeout=60.0, **kw)
    plan = plan_run(cfg, tmp_path / 'params')
    launcher = Launcher(plan.nodes, echo=None)
    launcher.start()
    return plan, launcher


def running(launcher):
    return any('loop closed' in line for line in launcher.procs['pantograph_sim'].tail)


def stop(launcher):
    try:
        return launcher.stop()
    finally:
        for p in launcher.procs.values():
            p.signal(signal.SIGKILL)


def test_panto_run_realtime(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'realtime', '--duration', '3', '--no-record', '--bag',
                 str(bag), '--quiet')
    out = Output(proc)
    code = proc.wait(timeout=120)
    # 4: finished, degraded (on a loaded machine a realtime run may lose samples); the
    # report says so, and only then.
    assert code in (0, 4), out.text()
    out.join()
    text = out.text()
    assert (code == 4) == json.loads((bag / 'quality_report.json').read_text())['degraded']
    assert 'overruns' in text and 'current-collection quality' in text
    loop = json.loads((bag / 'loop_report.json').read_text())
    assert loop['ticks'] == 3000 and loop['steps'] == 3000
    # Ticks on absolute deadlines: 3000 ticks at 1 kHz cannot end before 3 s of wall
    # time (a loop that does not wait, or waits on the wrong clock, runs faster).
    assert loop['wall_time'] >= 3.0 - 2e-3, loop
    # clock_nanosleep(TIMER_ABSTIME) never returns before the deadline: every wake-up is
    # late by more than 0 and, even on a loaded machine, the median by less than a tick.
    j = loop['jitter_us']
    assert 0 < j['p50'] <= j['p99'] <= j['max'], j
    assert j['p50'] < 1000.0, j
    # An overrun is a tick whose work ended past the next deadline: a loop of a few
    # microseconds of work per tick overruns on a minority of ticks, even under load
    # (a counter that counts every tick, or none that can be right, fails here).
    assert loop['overrun_rate'] == pytest.approx(loop['overruns'] / loop['ticks'])
    assert loop['overruns'] < 0.5 * loop['ticks'], loop
    # Most ticks found the previous tick's answer in time (the loop closed).
    assert loop['closed_ticks'] > 0.5 * loop['ticks'], loop
    report = json.loads((bag / 'quality_report.json').read_text())
    # Best effort may drop samples in realtime (a start on a busy machine lost 10 %):
    # most arrive, or the report is degraded and counts the loss.
    lost = [r for r in report['reasons'] if 'samples lost' in r]
    assert report['whole']['samples'] > 2700 or (report['degraded'] and lost), report
    assert 100 < report['whole']['fm'] < 135


def _set(probe, node, **values):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter as P
    client = probe.node.create_client(SetParameters, f'/{node}/set_parameters')
    assert client.wait_for_service(timeout_sec=10)
    req = SetParameters.Request()
    req.parameters = [P(name, value=value).to_parameter_msg()
                      for name, value in values.items()]
    future = client.call_async(req)
    wait_until(future.done, 10, f'set_parameters on {node}')
    return future.result().results


def test_bad_commands_and_parameters(probe, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    diags = Diagnostics(probe)
    pub = probe.node.create_publisher(WrenchStamped, 'actuator/command', COMMAND_QOS)
    # 'hold': a stall of this VM (40-80 ms here) trips the 50 ms watchdog, whose default
    # action zeroes the accepted command before its value can be read back. The run is
    # long enough for every step below; the test stops it.
    plan, launcher = start_loop(tmp_path, duration=60.0, watchdog_action='hold')
    try:
        wait_until(lambda: running(launcher), 60, 'the loop to close')
        wait_until(lambda: pub.get_subscription_count() >= 1, 10, 'the command match')
        for f in (math.nan, math.inf, -math.inf, 5000.0, 25.0):
            msg = WrenchStamped()
            msg.wrench.force.z = f
            pub.publish(msg)

        def counted():
            d = diags.get('pantograph_sim: loop')
            return d and d['rejected_commands'] == '4' and d['accepted_commands'] == '1' \
                and float(d['command_n']) == 25.0 and d
        d = wait_until(counted, 10, lambda: 'the refused commands in /diagnostics, got '
                       f'{diags.get("pantograph_sim: loop")}')
        assert d['level'] == 1  # WARN: commands were refused
        assert any('refused actuator command' in line
                   for line in launcher.procs['pantograph_sim'].tail)

        # Safety parameters are read-only while the node runs (issue 9).
        for name, value in (('watchdog_action', 'zero_command'), ('watchdog_s', 1.0),
                            ('command_limit', 20.0), ('mode', 'lockstep')):
            bad = _set(probe, 'pantograph_sim', **{name: value})
            assert not bad[0].successful and 'read-only' in bad[0].reason.lower(), name
            assert name in bad[0].reason
        bad = _set(probe, 'quality_monitor', limit_profile='nonsense')
        assert not bad[0].successful and 'limit_profile' in bad[0].reason
        assert 'en50367, monorail' in bad[0].reason
        ok = _set(probe, 'quality_monitor', diagnostics_period_s=0.5)
        assert ok[0].successful
        ok = _set(probe, 'pantograph_sim', retry_s=0.4)
        assert ok[0].successful
        msg = WrenchStamped()
        msg.wrench.force.z = 1500.0  # still beyond the limit the refused set left in force
        pub.publish(msg)
        wait_until(lambda: diags.get('pantograph_sim: loop')['rejected_commands'] == '5', 10,
                   'the command refused under the unchanged limit')
        ticks = int(diags.get('pantograph_sim: loop')['ticks'])
        wait_until(lambda: int(diags.get('pantograph_sim: loop')['ticks']) > ticks, 10,
                   'the simulation to keep ticking')
        assert all(p.returncode is None for p in launcher.procs.values())
    finally:
        stop(launcher)


def test_catenary_killed_watchdog(probe, tmp_path):
    diags = Diagnostics(probe)
    plan, launcher = start_loop(tmp_path)
    try:
        wait_until(lambda: running(launcher), 60, 'the loop to close')
        wait_until(lambda: (diags.get('pantograph_sim: loop') or {}).get('level') in (0, 1),
                   10, 'a loop without error')
        launcher.procs['catenary'].signal(signal.SIGKILL)

        def error():
            d = diags.get('pantograph_sim: loop')
            return d and d['level'] == 2 and 'stale' in d['message'] and d
        d = wait_until(error, 10, 'an ERROR diagnostic from pantograph_sim')
        assert 'zero_command' in d['message'] and int(d['watchdog_trips']) == 1
        assert any('stale' in line for line in launcher.procs['pantograph_sim'].tail)
        ticks = int(d['ticks'])
        wait_until(lambda: int(diags.get('pantograph_sim: loop')['ticks']) > ticks, 10,
                   'the simulation to go on in its safe state')
        assert launcher.procs['pantograph_sim'].returncode is None
    finally:
        codes = stop(launcher)
    assert codes['pantograph_sim'] == 0 and codes['catenary'] == -signal.SIGKILL


def _child(pid: int, module: str) -> int:
    """Pid of the child of ``pid`` running ``module``."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            cmd = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        ppid = int(stat.rsplit(')', 1)[1].split()[1])
        if ppid == pid and module.encode() in cmd:
            return int(entry.name)
    return 0


def test_panto_run_catenary_killed(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'realtime', '--duration', '8', '--no-record', '--bag',
                 str(bag))
    out = Output(proc)
    try:
        out.wait_for('loop closed', 60)
        pid = wait_until(lambda: _child(proc.pid, 'panto_ros.nodes.catenary'), 5,
                         'the catenary process')
        os.kill(pid, signal.SIGKILL)
        assert proc.wait(timeout=60) == 1, out.text()
    finally:
        proc.kill()
    out.join()
    assert "node 'catenary' died (killed by SIGKILL)" in out.text()
    # The others were stopped in order: the monitor still wrote its report.
    assert (bag / 'quality_report.json').is_file()


def test_panto_run_sigint(domain, tmp_path):
    bag = tmp_path / 'bag'
    proc = panto('run', '--mode', 'lockstep', '--duration', '8', '--no-record', '--bag',
                 str(bag))
    out = Output(proc)
    try:
        out.wait_for('loop closed', 60)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130, out.text()
    finally:
        proc.kill()
    out.join()
    assert 'interrupted' in out.text()
    report = json.loads((bag / 'quality_report.json').read_text())
    loop = json.loads((bag / 'loop_report.json').read_text())
    assert loop['interrupted'] and loop['steps'] < 8000
    # Every step the simulation took reached the monitor before it reported.
    assert report['whole']['samples'] in (loop['steps'], loop['steps'] - 1)


@pytest.mark.slow
def test_panto_run_default(domain, tmp_path):
    """The README's main-job command: no arguments but the bag folder and no recorder."""
    proc = panto('run', '--no-record', '--bag', str(tmp_path / 'bag'), '--quiet')
    out = Output(proc)
    code = proc.wait(timeout=300)
    assert code in (0, 4), out.text()  # 4: degraded (a loaded machine), and said so
    out.join()
    report = json.loads((tmp_path / 'bag' / 'quality_report.json').read_text())
    assert (code == 4) == report['degraded']
    assert ('verdict: DEGRADED' in out.text()) == report['degraded']
    assert '[pass]' in out.text()


def test_realtime_equals_simulate_while_the_loop_closes(probe, tmp_path):
    """At 10 Hz the loop closes within a tick: realtime then gives the batch values.

    A tick whose answer is late (a scheduling hiccup longer than the 100 ms period)
    extrapolates the wire and leaves the batch trajectory for good, so the comparison
    runs up to the first late tick. The period is that long because this VM stalls even
    a SCHED_FIFO thread for tens of milliseconds (bench/bench_latency.py, idle, 2026-12-12:
    p99 40 ms, max 59 ms, 747 of 10 000 wake-ups more than 5 ms late); at 50 Hz the first
    late tick came at 1-25 in every run then. The comparison is the same at any period:
    batch and realtime take the same steps of 0.1 s (the lumped pantograph's exact
    linear step and the simple line are stable at any step).
    """
    from geometry_msgs.msg import WrenchStamped
    import numpy as np
    from rclpy.qos import qos_profile_sensor_data

    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics.simulation import simulate
    rate, ticks = 10.0, 80  # 8 s, 555 m: within the 600 m line
    period_ns = int(1e9 / rate)
    got = {}
    probe.node.create_subscription(
        WrenchStamped, 'contact_force',
        lambda m: got.__setitem__(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                  m.wrench.force.z), qos_profile_sensor_data)
    cfg = RunConfig(mode='realtime', duration=ticks / rate, rate_hz=rate, record=False,
                    bag=str(tmp_path / 'bag'), start_timeout=60.0, watchdog_s=0.3)
    cfg.params = {'pantograph_sim': {'wait_for': ['contact_force>=3']}}
    plan = plan_run(cfg, tmp_path / 'params')
    out = run(plan, timeout=120, echo=None, log=None, handle_signals=False)
    assert out.outcome is Outcome.FINISHED, (out.outcome, out.node, out.codes, out.tails)
    loop = json.loads(plan.loop_report_path.read_text())
    assert loop['ticks'] == ticks
    last = (loop['first_late_tick'] or ticks + 1) - 1  # forces t_1..t_last: lockstep values
    # The loop closes on nearly every tick, and without a late answer for at least 0.5 s
    # of simulated time (5 ticks; a 100 ms stall came after 0.7 s in one run here). A
    # hiccup can land anywhere, so the unbroken stretch asked for is the part a loaded
    # machine still gives.
    assert loop['closed_ticks'] >= 0.9 * ticks, loop
    assert last >= rate / 2, loop
    speed = 250 / 3.6
    batch = simulate(load_pantograph('en50318_reference'), load_catenary('simple'),
                     speed=speed, distance=ticks * speed / rate, dt=1.0 / rate)
    assert batch.force.size == ticks
    compared = 0
    for k in range(1, last + 1):
        t = k * period_ns
        if t in got:  # best effort: a sample may be missing at the probe
            assert abs(got[t] - batch.force[k - 1]) <= 1e-9, (k, got[t], batch.force[k - 1])
            compared += 1
    # The probe is best effort too, but on one machine it loses next to nothing.
    assert compared >= 0.9 * last, (compared, last, len(got))
    assert np.isfinite(list(got.values())).all()
