"""Lockstep over real DDS equals the batch simulator, and the monitor equals both.

The pantograph_sim, catenary and quality_monitor processes run on the test's own
domain; a probe node in the test records every stream. The recorder (branch bag) is
left out here; the combined test with it is the lead's.
"""

import json
import math
import signal
import threading

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.nodes.common import DIAGNOSTICS_QOS, LOCKSTEP_QOS, WIRE_JOINT, stamp_ns
from panto_ros.physics import quality
from panto_ros.physics.simulation import simulate
from panto_ros.run.config import RunConfig
from panto_ros.run.exits import Outcome
from panto_ros.run.outcome import run
from panto_ros.run.plan import LINE_REPORT, plan_run

from .conftest import wait_until


def _subscribe(probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    rec = {k: [] for k in ('force', 'wire', 'odom', 'state', 'clock', 'diag')}

    n = probe.node
    n.create_subscription(WrenchStamped, 'contact_force', lambda m: rec['force'].append(
        (stamp_ns(m.header.stamp), m.wrench.force.z)), LOCKSTEP_QOS)
    n.create_subscription(JointState, 'wire/excitation', lambda m: rec['wire'].append(
        (stamp_ns(m.header.stamp), m.name[0], m.position[0], m.velocity[0])), LOCKSTEP_QOS)
    n.create_subscription(Odometry, 'train/odometry', lambda m: rec['odom'].append(
        (stamp_ns(m.header.stamp), m.pose.pose.position.x, m.twist.twist.linear.x)), LOCKSTEP_QOS)
    n.create_subscription(JointState, 'panhead/state', lambda m: rec['state'].append(
        (stamp_ns(m.header.stamp), list(m.name), list(m.position))), LOCKSTEP_QOS)
    n.create_subscription(Clock, '/clock', lambda m: rec['clock'].append(stamp_ns(m.clock)),
                          LOCKSTEP_QOS)
    n.create_subscription(DiagnosticArray, '/diagnostics', lambda m: rec['diag'].extend(
        (s.name, s.level[0], {kv.key: kv.value for kv in s.values}) for s in m.status),
        DIAGNOSTICS_QOS)
    return rec


def run_lockstep(probe, tmp_path, pantograph='en50318_reference', duration=3.0,
                 speed_kmh=250.0, meddle=None):
    rec = _subscribe(probe)
    cfg = RunConfig(pantograph=pantograph, catenary='simple', speed_kmh=speed_kmh,
                    mode='lockstep', duration=duration, record=False,
                    bag=str(tmp_path / 'bag'), start_timeout=60.0)
    # The probe listens too: count it in the start conditions.
    cfg.params = {'pantograph_sim': {'wait_for': ['contact_force>=3', 'panhead/state>=1',
                                                  '/clock>=1']},
                  'catenary': {'wait_for': ['train/odometry>=2', 'wire/excitation>=2',
                                            '/line/geometry>=1']}}
    plan = plan_run(cfg, tmp_path / 'params')
    meddlers = []

    def on_start(launcher):  # disturbs the running loop from a thread
        if meddle is not None:
            meddlers.append(threading.Thread(target=meddle, args=(launcher, rec),
                                             daemon=True))
            meddlers[0].start()
    try:
        out = run(plan, timeout=180, echo=None, log=None, handle_signals=False,
                  on_start=on_start)
    finally:
        for m in meddlers:
            m.join(10)
    assert out.outcome is Outcome.FINISHED, (out.outcome, out.node, out.codes, out.tails)
    assert all(c == 0 for c in out.codes.values()), (out.codes, out.tails)
    n = plan.steps
    # The probe (in this process) may lag the loop on a loaded machine: wait for every
    # stream it checks, state and clock included.
    wait_until(lambda: len(rec['force']) >= n + 1 and len(rec['wire']) >= n + 1
               and len(rec['odom']) >= n and len(rec['state']) >= n + 1
               and len(rec['clock']) >= n + 1, 60,
               lambda: f'every sample at the probe ({n} steps; got '
               f'{ {k: len(v) for k, v in rec.items()} })')
    return plan, rec, json.loads(plan.report_path.read_text())


def _check(plan, rec, report, pantograph, speed):
    n = plan.steps
    dt = 1.0 / 1000.0
    # Every stream carries one sample per step: t0..tN, odometry t1..tN.
    assert [t for t, _ in rec['force']] == [round(i * 1e6) for i in range(n + 1)]
    assert [w[0] for w in rec['wire']] == [round(i * 1e6) for i in range(n + 1)]
    assert [o[0] for o in rec['odom']] == [round(i * 1e6) for i in range(1, n + 1)]
    assert len(rec['state']) == n + 1 and len(rec['clock']) == n + 1
    assert all(w[1] == WIRE_JOINT for w in rec['wire'])
    p = load_pantograph(pantograph)
    assert rec['state'][0][1] == list(p.dof_names)

    batch = simulate(p, load_catenary('simple'), speed=speed, distance=n * speed * dt,
                     dt=dt)
    assert batch.force.size == n
    # The nodes run the batch's code on this machine with its BLAS settings, in their own
    # processes; the float64 values cross DDS unchanged. Measured: equal to the bit (also
    # on the Sandybridge BLAS kernel). The bounds (1e-11 of the force, 1e-10 of the wire
    # height) leave room for a process's round-off, not for a step done otherwise.
    force = np.array([f for _, f in rec['force'][1:]])
    assert abs(rec['force'][0][1] - batch.initial_force) <= 1e-9
    assert np.max(np.abs(force - batch.force)) <= 1e-9
    wire = np.array([w[2] for w in rec['wire'][1:]])
    assert np.max(np.abs(wire - batch.wire_z)) <= 1e-12
    pos = np.array([o[1] for o in rec['odom']])
    assert np.max(np.abs(pos - batch.position)) <= 1e-9

    # The monitor's indices equal the batch report and the recomputation from the
    # recorded samples (the same samples, so to rounding).
    times = np.array([t for t, _ in rec['force'][1:]]) / 1e9
    whole = quality.compute(force, pos, time=times)
    ev_batch = batch.quality()
    for key in ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
                'loss_of_contact_percent'):
        got = report['whole'][key]
        assert math.isclose(got, getattr(whole, key), rel_tol=1e-9, abs_tol=1e-9), key
        if ev_batch.samples:
            assert math.isclose(report['evaluation'][key], getattr(ev_batch, key),
                                rel_tol=1e-9, abs_tol=1e-9), key
    assert report['whole']['samples'] == n
    assert report['evaluation']['samples'] == ev_batch.samples
    assert report['unpaired_samples'] == 0
    assert math.isclose(report['speed_kmh'], speed * 3.6)
    assert report['evaluation']['checks'], 'limit checks in the report'


def test_lockstep_equals_simulate(probe, tmp_path):
    plan, rec, report = run_lockstep(probe, tmp_path, duration=3.0)
    _check(plan, rec, report, 'en50318_reference', 250 / 3.6)
    loop = json.loads(plan.loop_report_path.read_text())
    assert loop['steps'] == plan.steps and loop['state'] == 'done'
    assert loop['retransmits'] == 0
    # Each sample's cost is the sum of its stages and the line step (the same clock
    # readings), so no stage's max exceeds the cost's, nor the cost's their sum.
    line = json.loads((plan.bag / LINE_REPORT).read_text())
    stages = line['stages_us']
    assert set(stages) == {'before_step', 'wire_out', 'odometry_out'}
    top = line['step_us']['max']
    for st in stages.values():
        assert 0 <= st['p50'] <= st['p99'] <= st['max'] <= top + 1e-3
    assert top <= sum(st['max'] for st in stages.values()) + line['physics_us']['max'] + 1e-3
    # The simple line has no part of a step to solve ahead (test_overlap_lockstep and
    # test_deviation_lockstep have FE lines that do): nothing is timed as such.
    assert line['ahead_n'] == 0


@pytest.mark.slow
@pytest.mark.parametrize('pantograph', ['dsa380_three_mass', 'ec160_two_mass'])
def test_lockstep_other_models(probe, tmp_path, pantograph):
    plan, rec, report = run_lockstep(probe, tmp_path, pantograph=pantograph, duration=5.0,
                                     speed_kmh=300.0)
    _dedupe(rec)  # a step slower than retry_s on a loaded machine is re-sent: legitimate
    _check(plan, rec, report, pantograph, 300 / 3.6)


def _dedupe(rec):
    """Keep one sample per stamp on every stream (a re-send repeats force and wire)."""
    for key in ('force', 'wire', 'odom'):
        rec[key] = _once_per_stamp(rec[key])
    rec['state'] = _once_per_stamp([(t, tuple(n), tuple(p)) for t, n, p in rec['state']])
    rec['state'] = [(t, list(n), list(p)) for t, n, p in rec['state']]
    rec['clock'] = sorted(set(rec['clock']))


def _once_per_stamp(samples):
    """Drop re-sent copies (same stamp), checking that each copy equals the original."""
    out = {}
    for s in samples:
        if s[0] in out:
            assert out[s[0]] == s, ('a re-send differs from the original', s, out[s[0]])
        else:
            out[s[0]] = s
    return [out[t] for t in sorted(out)]


def test_lockstep_survives_a_frozen_catenary(probe, tmp_path):
    """The catenary frozen mid-run (SIGSTOP): the loop resumes, still exact.

    The pantograph's watchdog trips and it re-sends the unanswered force every retry_s;
    the catenary stays frozen until /diagnostics shows both, then thaws, answers the
    queued samples (the re-sends are answered again, as duplicates) and the run ends
    with every step equal to simulate().
    """
    frozen = {}

    def tripped_and_resent(rec):
        return any(name == 'pantograph_sim: loop' and level == 2
                   and int(values.get('retransmits', 0)) >= 1
                   for name, level, values in list(rec['diag']))

    def freeze(launcher, rec):
        # At the sim's 'loop closed' line (its log, not the probe, which may lag): 3000
        # lockstep round trips over DDS take far longer than reading one log line, so
        # the freeze lands mid-run; the watchdog trip below proves it did.
        sim = launcher.procs['pantograph_sim']
        wait_until(lambda: any('loop closed' in ln for ln in list(sim.tail)), 90,
                   'the loop to close')
        cat = launcher.procs['catenary']
        cat.signal(signal.SIGSTOP)
        frozen['steps'] = len(rec['force'])
        try:
            wait_until(lambda: tripped_and_resent(rec) or sim.returncode is not None, 30,
                       'an ERROR diagnostic with a re-send from pantograph_sim')
        finally:
            cat.signal(signal.SIGCONT)
        frozen['tripped'] = tripped_and_resent(rec)

    plan, rec, report = run_lockstep(probe, tmp_path, duration=3.0, meddle=freeze)
    assert frozen.get('tripped'), ('the run ended before the freeze', frozen)
    assert frozen['steps'] < plan.steps, frozen
    _dedupe(rec)
    _check(plan, rec, report, 'en50318_reference', 250 / 3.6)
    loop = json.loads(plan.loop_report_path.read_text())
    assert loop['steps'] == plan.steps and loop['state'] == 'done'
    assert loop['retransmits'] >= 1 and loop['watchdog_trips'] >= 1, loop
