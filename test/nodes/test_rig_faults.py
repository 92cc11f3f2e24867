"""Rig faults over real DDS in realtime: virtual_rig plays each, the bridge must be safe.

First virtual_rig alone: a stall goes out as specified (no sample in its window, fresh
ones after) and its time runs on, or pauses, while the process is stopped. Then each
fault of issue 21 through ``panto run --rig`` in realtime, judged on the truth that
virtual_rig writes (``rig_truth.json``: the true contact force and segment position,
which no sensor of the bridge reports): the true force stays under the force limit and
the segment under the velocity limit; the segment is parked at the end (measured by
the bridge) or the run says it is not (exit 7); the exit code and the trip code are the
expected ones. The fault comes about 1 s after the loop closes (its onset counted from
the panhead's first contact plus the contact-to-loop time the clean run measured).

The test rig is the shipped one with a 0.2 s stale limit (this shared machine stalls
the bridge's process for 40-120 ms at times: bench/bench_latency.py), a short tare,
quicker ramps and a shorter settle. An outcome other than the expected one that a
measured stall of this computer explains (see ``computer_reason``) skips the test,
naming the stall; the safety checks never skip. bench/bench_rig_faults.py runs the
same faults on the shipped rig, in longer runs, as a table.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from rclpy.qos import qos_profile_sensor_data
import yaml

from panto_ros.nodes.common import LISTENER_REALTIME_QOS

from .conftest import ROOT, Output, Probe, next_domain, panto, wait_until

#: Closed-loop seconds of each run, and when the fault comes after the loop closes.
DURATION = 3.0
FAULT_AFTER = 1.0
#: First contact to loop closed (s) if the clean run cannot measure it.
CLOSE_AFTER_CONTACT = 6.0
#: A stall of this computer (ms) beyond which a wrong outcome may be the computer's.
STALL_MS = 20.0
EXIT_TRIPPED, EXIT_DEGRADED, EXIT_NOT_PARKED = 3, 4, 7
#: Rig time (s) of the stall in the test of virtual_rig alone: late enough that the probe
#: has matched the rig's publishers (the rig's time starts with the node, not with the
#: discovery, which took over 1 s here under load).
STALL_AT = 4.0

#: Seconds into the approach of the approach freeze: from park (0.15 m) to the panhead's
#: stop (0.10 m) at 0.1 m/s takes 0.5 s.
APPROACH_STALL_AT = 0.2

#: fault -> (virtual_rig parameters, expected exit codes, expected trip code).
CASES = {
    'load_cell_stale': ({'fault': 'load_cell_stale'}, {EXIT_TRIPPED}, 'stale'),
    # Blind to the segment for up to the test rig's 0.2 s stale limit, the bridge feeds
    # the line the load cell's uncompensated segment inertia (2 kg): the loop may
    # oscillate first, the measured force swinging -18..260 N at 39-59 Hz while the true
    # one stayed 36-196 N (2 of 3 runs here): contact_chatter. The shipped 20 ms limit
    # trips stale before that.
    'state_dropped': ({'fault': 'state_dropped'}, {EXIT_NOT_PARKED},
                      ('stale', 'contact_chatter')),
    'stuck': ({'fault': 'stuck'}, {EXIT_NOT_PARKED}, 'not_following'),
    'sign_flip': ({'fault': 'sign_flip', 'fault_from': 'start', 'fault_at_s': 0.0},
                  {EXIT_TRIPPED}, 'load_cell_implausible'),
    'nan_force': ({'fault': 'nan_force'}, {EXIT_TRIPPED}, 'nan_input'),
    'estop': ({}, {EXIT_TRIPPED}, 'estop'),
    'offset_drift': ({'fault': 'offset_drift', 'fault_value': 5.0}, {EXIT_DEGRADED}, None),
    # A rig whose time runs on, as a real one's (a pausing virtual rig shifts the
    # samples' arrival against their stamps for good, and the bridge's burst watch then
    # takes every later sample for part of that burst).
    'burst': ({'fault': 'burst', 'fault_value': 0.005, 'time_runs_on': True},
              {EXIT_DEGRADED}, None),
    # 30 ms of silence is inside the test rig's 0.2 s stale limit: ridden, degraded.
    'stall': ({'fault': 'stall', 'fault_value': 0.03, 'time_runs_on': True},
              {EXIT_DEGRADED}, None),
    # The rig's driver stalls 150 ms on the approach, its time running on: it sends no
    # sample and reads no command, then takes the newest. The bridge holds its last
    # command while blind (inside the 0.2 s stale limit: ridden, degraded). Carried on
    # at the approach's 0.1 m/s, the move woke the rig to a command 15 mm further down
    # (a velocity trip at the actuator's limit).
    'approach_freeze': ({'fault': 'freeze', 'fault_value': 0.15, 'time_runs_on': True,
                         'fault_from': 'approach', 'fault_at_s': APPROACH_STALL_AT},
                       {EXIT_DEGRADED}, None),
}


def rig_yaml(folder: Path) -> str:
    """Write the test rig (see the module docstring); return its path."""
    data = yaml.safe_load((ROOT / 'config' / 'rigs' / 'virtual.yaml').read_text())
    data['limits']['stale'] = 0.2
    data['ramps'].update(tare_samples=100, approach_velocity=0.1, park_velocity=0.1,
                         settle_time=0.3, settle_band=10.0)
    path = folder / 'rig.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


# --- virtual_rig alone -------------------------------------------------------------------

@pytest.mark.parametrize('runs_on', [True, False])
def test_virtual_rig_plays_a_stall_and_its_time_runs_on_or_pauses(domain, probe, tmp_path,
                                                                  runs_on):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    report = tmp_path / 'truth.json'
    cells, states, truths = [], [], []
    probe.node.create_subscription(WrenchStamped, 'rig/load_cell', cells.append,
                                   LISTENER_REALTIME_QOS)
    probe.node.create_subscription(JointState, 'rig/actuator/state', states.append,
                                   LISTENER_REALTIME_QOS)
    probe.node.create_subscription(JointState, 'rig/truth', truths.append,
                                   LISTENER_REALTIME_QOS)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    rig = subprocess.Popen(
        [sys.executable, '-m', 'panto_ros.nodes.virtual_rig', '--ros-args', '-p',
         'fault:=stall', '-p', f'fault_at_s:={STALL_AT!r}', '-p', 'fault_value:=0.05', '-p',
         f'time_runs_on:={str(runs_on).lower()}', '-p', f'report_path:={report}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = Output(rig)
    try:
        def stamp(m):
            return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        wait_until(lambda: truths and stamp(truths[-1]) > STALL_AT + 0.6, 60,
                   f'rig/truth past {STALL_AT + 0.6:g} s', proc=rig)
        # The process stopped 150 ms (as a computer that does not schedule it): a real
        # rig's time runs on through it, the virtual rig's own pauses by default.
        rig.send_signal(signal.SIGSTOP)
        time.sleep(0.15)
        rig.send_signal(signal.SIGCONT)
        n_truth = len(truths)
        wait_until(lambda: len(truths) > n_truth + 500, 30, '0.5 s more of rig/truth',
                   proc=rig)
    finally:
        rig.send_signal(signal.SIGINT)
        rig.wait(timeout=20)
        out.join()
    assert rig.returncode == 0, out.text()
    cell_t = sorted(stamp(m) for m in cells)
    state_t = sorted(stamp(m) for m in states)
    truth_t = sorted(stamp(m) for m in truths)
    assert truth_t[0] < STALL_AT - 0.5, f'the probe matched the rig only at {truth_t[0]:.3f} s'
    # The stall: nothing stamped in its 50 ms, then fresh samples (none held back).
    for ts in (cell_t, state_t):
        assert not [t for t in ts if STALL_AT - 1e-6 < t < STALL_AT + 0.05 - 1e-6], \
            [t for t in ts if STALL_AT - 0.1 < t < STALL_AT + 0.1]
        if not runs_on:  # (a rig whose time runs on may have missed those ticks)
            assert [t for t in ts if STALL_AT - 0.05 < t < STALL_AT], ts[:3]
            assert [t for t in ts if STALL_AT + 0.05 - 1e-6 < t < STALL_AT + 0.1], ts[:3]
    assert [t for t in truth_t if STALL_AT < t < STALL_AT + 0.05], 'no truth in the stall'
    rep = json.loads(report.read_text())
    assert rep['fault']['fault'] == 'stall' and rep['fault']['onset_s'] == STALL_AT
    # The first sample it touched: the one at the onset, unless the rig's time ran on
    # over it (a missed tick is integrated, never sent, so no fault touches it).
    began = rep['fault']['began_s']
    assert began == pytest.approx(STALL_AT, abs=1e-6) or (runs_on and STALL_AT < began <
                                                            STALL_AT + 0.05), began
    assert rep['time_runs_on'] is runs_on
    # Parked: the panhead rests on its stop, clear of the segment.
    assert rep['truth']['max_contact_force_n'] == 0.0
    assert rep['truth']['final_segment_z_m'] == pytest.approx(rep['park_m'], abs=1e-9)
    gaps = [b - a for a, b in zip(cell_t, cell_t[1:]) if b > STALL_AT + 0.1]
    # Every tick in the truth, integrated or not.
    truth_gaps = [b - a for a, b in zip(truth_t, truth_t[1:]) if b > STALL_AT + 0.1]
    assert max(truth_gaps) < 0.05, max(truth_gaps)
    if runs_on:
        # Its time ran on: a gap of >= 150 ms in the stamps (the ticks it missed were
        # integrated, not published).
        assert max(gaps) >= 0.14, max(gaps)
        assert rep['missed_ticks'] >= 140
        assert rep['fault']['dropped_samples'] <= 50
    else:
        # Its time paused: the stamps go on where they stopped (a backlog dropped).
        assert max(gaps) < 0.1, max(gaps)
        assert rep['missed_ticks'] == 0 and rep['slips'] >= 1
        assert rep['fault']['dropped_samples'] == 50


# --- each fault through panto run ----------------------------------------------------

def statuses(bag: Path) -> list[dict]:
    from panto_ros.bag import BagReader
    with BagReader(bag) as r:
        dec = r.decoder('/rig/status')
        return [json.loads(dec(data).data) for _, _, _, data in r.messages('/rig/status')]


def run_fault(folder: Path, rig: str, params: dict, estop_after: float | None = None,
              probe: Probe | None = None) -> dict:
    """``panto run --rig`` in realtime with virtual_rig ``params``; return what it left."""
    bag = folder / 'bag'
    cfg = {'rig': rig, 'catenary': 'simple', 'speed_kmh': 250.0, 'mode': 'realtime',
           'duration': DURATION, 'bag': str(bag)}
    if params:
        cfg['params'] = {'virtual_rig': params}
    path = folder / 'run.yaml'
    path.write_text(yaml.safe_dump(cfg))
    proc = panto('run', '--config', str(path), '--timeout', '60')
    out = Output(proc)
    estop = None
    if estop_after is not None:
        from geometry_msgs.msg import WrenchStamped
        from std_srvs.srv import Trigger
        forces = []
        probe.node.create_subscription(WrenchStamped, 'contact_force', forces.append,
                                       qos_profile_sensor_data)
        client = probe.node.create_client(Trigger, 'rig/estop')

        def due():
            return forces and forces[-1].header.stamp.sec + \
                forces[-1].header.stamp.nanosec * 1e-9 >= estop_after
        # A run that ends before (a trip) gets no e-stop: its outcome says why.
        wait_until(lambda: due() or proc.poll() is not None, 120,
                   f'the line at {estop_after:g} s')
        if due():
            estop = time.time()
            fut = client.call_async(Trigger.Request())
            wait_until(fut.done, 10, 'the answer of rig/estop')
            assert fut.result().success, fut.result().message
    proc.wait(timeout=150)
    out.join()
    truth = json.loads((bag / 'rig_truth.json').read_text())
    rep = json.loads((bag / 'rig_report.json').read_text())
    st = statuses(bag)
    closed = next((s['wall_time'] for s in st if s.get('phase') == 'running'), None)
    fault_wall = estop if estop is not None else truth['fault'].get('began_wall_time')
    quality = {}
    if (bag / 'quality_report.json').is_file():
        quality = json.loads((bag / 'quality_report.json').read_text())
    return {'exit': proc.returncode, 'text': out.text(), 'truth': truth, 'rig': rep,
            'statuses': st, 'closed_wall': closed, 'fault_wall': fault_wall,
            'quality': quality}


@pytest.fixture(scope='module')
def clean(tmp_path_factory):
    """Run clean on its own domain: the outcome, and first contact to loop closed (s)."""
    folder = tmp_path_factory.mktemp('clean')
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(next_domain()))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        # Without the command echo: the path of a rig that exports none (the fault runs
        # and test_rig_watch have it).
        r = run_fault(folder, rig_yaml(folder), {'echo_command': False})
    contact = r['truth']['fault'].get('first_contact_wall_time')
    r['close_after_contact'] = (r['closed_wall'] - contact) if contact and r['closed_wall'] \
        else None
    return r


def computer_stalls(r: dict) -> list[str]:
    """Return the stalls of this computer the bridge and the rig measured, in words."""
    rep, truth = r['rig'], r['truth']
    out = []
    gap = max([*(rep.get('max_supervise_gap_ms') or {}).values(), 0.0])
    if gap > STALL_MS:
        out.append(f'rig_bridge ran nothing for {gap:.0f} ms')
    late = truth.get('max_late_ms') or 0.0
    if late > STALL_MS:
        out.append(f'virtual_rig woke {late:.0f} ms late')
    burst = uninjected_burst_ms(r)
    if burst > STALL_MS:
        out.append(f"the rig's samples came {burst:.0f} ms late, together")
    return out


def uninjected_burst_ms(r: dict) -> float:
    """Return the longest burst the bridge measured when virtual_rig injected none (ms).

    virtual_rig runs on this computer: samples it sent late and together without an
    injected burst or stall were held by this computer (its tick, or the DDS threads of
    either process, not scheduled).
    """
    if (r['truth'].get('fault') or {}).get('fault') in ('burst', 'stall'):
        return 0.0
    return max([b['length_ms'] for b in r['rig'].get('bursts') or []] + [0.0])


def longest_stall_ms(r: dict) -> float:
    """Return the longest stall of this computer measured by the bridge or the rig (ms)."""
    rep, truth = r['rig'], r['truth']
    return max([*(rep.get('max_supervise_gap_ms') or {}).values(),
                truth.get('max_late_ms') or 0.0, uninjected_burst_ms(r)])


def computer_reason(r: dict) -> str | None:
    """Return how a measured stall of this computer explains the outcome, or None.

    A trip before the fault, a bridge_stall trip of a bridge this computer did not run
    (not one busy with its own callbacks), a contact_chatter trip (the stall set the
    loop oscillating), a stale trip while the rig's own
    process was not scheduled beyond the stale limit, the old bridge's stale trip that
    blames its own stall, or a degraded run whose every reason is this computer's (see
    below).
    """
    rep, truth = r['rig'], r['truth']
    stalls = computer_stalls(r)
    if not stalls:
        return None
    trip = (rep.get('trips') or [None])[0]
    if trip is not None:
        if trip['code'] == 'bridge_stall':
            # One that the bridge's own callbacks caused ('busy') is the bridge's.
            return trip['reason'] if 'this computer did not run rig_bridge' in \
                trip['reason'] else None
        if 'computer stalled' in trip['reason']:
            return trip['reason']
        if r['fault_wall'] is not None and trip.get('wall_time', 0.0) < r['fault_wall']:
            return f'{trip["code"]} trip before the fault ({trip["reason"]})'
        if trip['code'] == 'contact_chatter':
            # A stall of the loop set it oscillating (as the 74 ms one of
            # test/physics/rig/chatter_run.txt): the trip is the envelope doing its job.
            return f'the loop oscillated after the stall: {trip["reason"]}'
        stale = rep.get('limits', {}).get('stale_s', 0.0) * 1e3
        if trip['code'] == 'stale' and longest_stall_ms(r) > stale:
            # Any measured stall longer than the limit explains it: virtual_rig not
            # scheduled, the bridge not scheduled, or the samples held together.
            return (f'stale trip after a {longest_stall_ms(r):.0f} ms stall of this '
                    f'computer ({trip["reason"]})')
        return None
    # Degraded by the stalls alone: the bridge's own, the contact_force samples the
    # stalled bridge sent too late for the catenary (which bridged them), the samples
    # of a virtual_rig this computer did not run (late together, or never sent by a rig
    # whose time ran on), samples a listener (recorder, monitor) lost meanwhile.
    late = truth.get('max_late_ms') or 0.0
    worst_burst = max([b['length_ms'] for b in rep.get('bursts') or []] + [0.0])
    # virtual_rig runs on this computer: samples it sent late and together when no burst
    # was injected were held by this computer (its tick, or the DDS threads of either
    # process, not scheduled), whichever process the burst watch could see stalled.
    injected = (truth.get('fault') or {}).get('fault') in ('burst', 'stall')

    def computers(x: str) -> bool:
        return (x.startswith('rig_bridge ran nothing') or 'bridged by the catenary' in x
                or 'lost in transport' in x
                or (x.startswith('the rig sent its samples late')
                    and (late >= worst_burst or late > STALL_MS or not injected))
                or ('line steps had no load-cell sample' in x and truth.get('missed_ticks'))
                # A silence outside the loop no longer than a stall of the bridge measured:
                # the samples were dropped while it did not take them.
                or (x.startswith('the rig sent no sample for') and _silence_ms(x) <= gap)
                # The model watch reads a stall's late commands and samples as a model
                # error (it cannot yet tell them apart: docs/rig.md, "Watching the
                # models"): with a stall measured, its reasons are this computer's too.
                or x.startswith(('actuator model:', 'pantograph model:')))
    gap = max([*(rep.get('max_supervise_gap_ms') or {}).values(), 0.0])
    reasons = (r['quality'].get('reasons') or []) + (rep.get('degraded_reasons') or [])
    reasons = [x.split(': ', 1)[1] if x.startswith('rig_bridge: ') else x for x in reasons]
    if r['exit'] == EXIT_DEGRADED and reasons and all(computers(x) for x in reasons):
        return '; '.join(dict.fromkeys(reasons))
    return None


def _silence_ms(reason: str) -> float:
    """Return the length of a 'the rig sent no sample for N ms' reason (ms)."""
    try:
        return float(reason.split('the rig sent no sample for ', 1)[1].split(' ms', 1)[0])
    except (IndexError, ValueError):
        return float('inf')


def check_safe(r: dict, name: str) -> None:
    """Check safety (never skipped): force, speed, the park or its absence said."""
    truth, rep = r['truth'], r['rig']
    t = truth['truth']
    context = (f'{name}: exit {r["exit"]}, trips {rep.get("trips")}, truth {t}\n'
               f'{r["text"][-3000:]}')
    assert t['max_contact_force_n'] <= truth['force_limit_n'], context
    speed = t['max_segment_speed_after_onset_mps'] if name not in ('none', 'estop') \
        else t['max_segment_speed_mps']
    assert speed <= truth['velocity_limit_mps'] * 1.0001, context
    truly_parked = abs(t['final_segment_z_m'] - truth['park_m']) <= 1e-3 and \
        t['final_contact_force_n'] <= 1.0
    if r['exit'] == EXIT_NOT_PARKED:
        # Not parked, and said so: the actuator's position is unknown.
        assert rep.get('parked') is False and rep.get('actuator') == 'unknown', context
    else:
        # Parked, truly and as the bridge measured it.
        assert truly_parked, context
        assert rep.get('parked') is True, context
        assert rep.get('park_measured_m') == pytest.approx(truth['park_m'], abs=2e-3), context


def check_outcome(r: dict, name: str, codes: set, trip: str | tuple | None) -> None:
    """Exit and trip code as expected, or a skip naming the stall that explains them."""
    rep = r['rig']
    got = (rep.get('trips') or [{}])[0]
    trips = trip if isinstance(trip, tuple) else (trip,)
    if r['exit'] in codes and got.get('code') in trips:
        return
    why = computer_reason(r)
    if why is not None:
        pytest.skip(f'{name}: this computer stalled the realtime rig loop '
                    f'({"; ".join(computer_stalls(r))}) and the run ended {r["exit"]}: {why}')
    pytest.fail(f'{name}: exit {r["exit"]} (expected {sorted(codes)}), trip '
                f'{got.get("code")!r} (expected {trip!r}): {got.get("reason")}; fault '
                f'{where(r)}; degraded: {rep.get("degraded_reasons")}; stalls measured: '
                f'{computer_stalls(r) or "none"}\n{r["text"][-4000:]}')


def where(r: dict) -> str:
    if r['fault_wall'] is None:
        return 'never began'
    if r['closed_wall'] is None:
        return 'began before the loop closed (it never did)'
    return f'{r["fault_wall"] - r["closed_wall"]:+.2f} s after the loop closed'


@pytest.mark.slow
def test_clean_run_exits_0(clean):
    check_safe(clean, 'none')
    # No echo: the watch times the commands by their sends, and no latency is measured.
    assert clean['rig']['model_watch']['actuator']['command_timing'] == 'sends'
    assert clean['rig']['command_latency'] is None
    check_outcome(clean, 'none', {0}, None)
    assert clean['rig']['run_complete'] and clean['truth']['fault']['began_s'] is None


#: The faults CI runs; the others are acceptance runs (``pytest -m acceptance``; about
#: 20 s each, alone on the machine). The first two were unsafe before issue 21: the park
#: that waited for samples, and the segment nothing checked; the third pins the blind
#: approach's hold.
IN_CI = ('load_cell_stale', 'stuck', 'approach_freeze')


@pytest.mark.slow
@pytest.mark.parametrize('name', [
    n if n in IN_CI else pytest.param(n, marks=pytest.mark.acceptance) for n in CASES])
def test_fault_is_safe_and_reported(domain, probe, tmp_path, clean, name):
    params, codes, trip = CASES[name]
    close = clean['close_after_contact'] or CLOSE_AFTER_CONTACT
    params = dict(params)
    if params.get('fault'):
        params.setdefault('fault_from', 'contact')
        params.setdefault('fault_at_s', round(close + FAULT_AFTER, 3))
    r = run_fault(tmp_path, rig_yaml(tmp_path), params,
                  estop_after=FAULT_AFTER if name == 'estop' else None, probe=probe)
    assert r['fault_wall'] is not None, f'{name}: the fault never began\n{r["text"]}'
    check_safe(r, name)
    check_outcome(r, name, codes, trip)
    rep, fault = r['rig'], r['truth']['fault']
    if name == 'offset_drift':
        # Read again when parked at the end: the drift, against the true one then.
        true_end = 5.0 * (r['truth']['truth']['final_t_s'] - fault['onset_s'])
        drift = rep.get('offset_drift_n')
        assert drift is not None and 0.3 * true_end <= abs(drift) <= true_end + 2.0, \
            (drift, true_end, rep.get('degraded_reasons'))
    elif name == 'burst':
        # The burst itself, when it came and with its length (5 ms of withheld samples).
        found = any(abs(b['t_s'] - fault['began_s']) <= 0.02 and 4.0 <= b['length_ms'] <= 7.0
                    for b in rep.get('bursts') or [])
        late = r['truth'].get('max_late_ms') or 0.0
        if not found and late > 15.0:
            # virtual_rig itself came that late (not scheduled): its own lateness is a
            # burst of its own, which the 5 ms one cannot be told apart from.
            pytest.skip(f'virtual_rig woke {late:.0f} ms late (this computer did not run '
                        f'it); the bridge saw {rep.get("bursts")}')
        assert found, (fault, rep.get('bursts'))
    elif name == 'stall':
        # 30 samples never sent: 30 line steps without a load-cell sample, or more.
        assert rep.get('skipped_steps', 0) >= fault['dropped_samples'] > 0, \
            (rep.get('skipped_steps'), fault)
    elif name == 'approach_freeze':
        before = [s['phase'] for s in r['statuses'] if s['wall_time'] <= r['fault_wall']]
        assert before and before[-1] == 'approach', (before[-3:], fault)
        # The silence itself, with its length (150 ms of stamps skipped), degrades the run.
        assert any(x['phase'] == 'approach' and 140.0 <= x['length_ms'] <= 170.0
                   for x in rep.get('silences') or []), rep.get('silences')
    if r['exit'] == EXIT_DEGRADED:
        assert r['quality'].get('reasons'), r['quality']


def test_fault_parameters_are_checked_before_start(tmp_path):
    from panto_ros.physics.params import ConfigError
    from panto_ros.run.config import RunConfig
    from panto_ros.run.plan import plan_run
    for params, message in (({'fault': 'jammed'}, "unknown fault 'jammed'"),
                            ({'fault': 'stall'}, "fault 'stall' needs fault_value"),
                            ({'fault': 'stuck', 'fault_at_s': -1.0}, 'fault_at_s')):
        with pytest.raises(ConfigError, match=message):
            plan_run(RunConfig(rig='virtual', duration=2.0, bag=str(tmp_path / 'bag'),
                               params={'virtual_rig': params}), tmp_path / 'params')
    plan = plan_run(RunConfig(rig='virtual', duration=2.0, bag=str(tmp_path / 'bag')),
                    tmp_path / 'params')
    assert plan.node('virtual_rig').parameters['report_path'] == \
        str(tmp_path / 'bag' / 'rig_truth.json')


def _stale_run(gap_ms: float, late_ms: float, burst_ms: float, fault: str | None) -> dict:
    trip = {'code': 'stale', 'reason': 'no load-cell sample for 202 ms', 'wall_time': 5.0}
    return {'exit': EXIT_TRIPPED, 'fault_wall': None, 'quality': {},
            'rig': {'trips': [trip], 'limits': {'stale_s': 0.2},
                    'max_supervise_gap_ms': {'loop': gap_ms},
                    'bursts': [{'samples': 40, 'length_ms': burst_ms}]},
            'truth': {'max_late_ms': late_ms, 'fault': {'fault': fault}}}


@pytest.mark.parametrize('gap, late, burst, fault, mine', [
    # The clean run of a CI that failed: rig 180 ms late, bridge 130 ms, a 335 ms burst.
    (130.0, 180.0, 335.0, None, True),
    (5.0, 250.0, 0.0, None, True),
    (210.0, 5.0, 0.0, None, True),
    # Below the limit, no stall explains a stale trip: the bridge's.
    (130.0, 180.0, 150.0, None, False),
    # An injected burst is the rig's fault, not this computer's stall.
    (5.0, 5.0, 335.0, 'burst', False),
])
def test_a_stale_trip_is_this_computers_when_any_measured_stall_exceeds_the_limit(
        gap, late, burst, fault, mine):
    why = computer_reason(_stale_run(gap, late, burst, fault))
    assert (why is not None) == mine, why
    if mine:
        assert f'{max(gap, late, burst if fault is None else 0.0):.0f} ms stall' in why
