"""A rig run's record says tripped: rig/status in the bag, rig_report.json, panto analyze."""

import json

import numpy as np
import pytest

from panto_ros import cli
from panto_ros.analysis import verdict
from panto_ros.bag import BagWriter, cdr

STALE = {'code': 'stale', 'reason': 'load cell sample is 25.0 ms old (limit 20.0 ms)',
         't': 3.25, 'value': 0.025, 'limit': 0.02}


def statuses(trip=STALE, parked=None, actuator=None):
    """rig/status as rig_bridge publishes it: phases, then the trip held, then the exit."""
    base = {'lifecycle': 'active', 'tare_n': 29.4, 'command_m': 0.03, 'loop_step': None}
    out = [dict(base, phase='taring', trip=None, message='phase taring'),
           dict(base, phase='running', trip=None, message='phase running', loop_step=10)]
    if trip is not None:
        out += [dict(base, phase='tripped', trip=dict(trip), message='phase tripped'),
                dict(base, phase='tripped', trip=dict(trip), message='exiting')]
    else:
        out.append(dict(base, phase='inactive', trip=None, message='exiting'))
    if parked is not None or actuator is not None:
        out[-1].update(parked=parked, actuator=actuator)
    return out


def test_rig_outcome_from_statuses():
    rig = verdict.rig_outcome(statuses())
    assert rig['tripped'] and rig['trip'] == STALE and rig['trips'] == 1
    assert rig['phase'] == 'tripped' and rig['park'] == verdict.PARK_NOT_STATED
    assert verdict.rig_outcome(statuses(parked=True, actuator='parked'))['park'] == \
        verdict.PARKED
    for parked, actuator in ((False, 'unknown'), (None, 'unknown'), (False, None)):
        assert verdict.rig_outcome(statuses(parked=parked, actuator=actuator))['park'] == \
            verdict.NOT_PARKED, (parked, actuator)
    calm = verdict.rig_outcome(statuses(trip=None))
    assert not calm['tripped'] and calm['trip'] is None and calm['phase'] == 'inactive'
    assert verdict.rig_outcome([]) is None and verdict.rig_outcome(None, None) is None
    # A second trip after a re-arm is counted; the first is the cause.
    force = dict(STALE, code='force', reason='contact force 400 N above 350 N for 10 ms')
    two = statuses() + statuses(trip=force)
    assert verdict.rig_outcome(two)['trips'] == 2
    assert verdict.rig_outcome(two)['trip'] == STALE


def test_rig_outcome_from_the_report_equals_the_bags():
    report = {'phase': 'tripped', 'tripped': True, 'exit_code': 3,
              'trips': [dict(STALE, wall_time=1.8e9)], 'parked': True, 'actuator': 'parked'}
    from_report = verdict.rig_outcome(report=report)
    from_bag = verdict.rig_outcome(statuses(parked=True, actuator='parked'))
    assert from_report == from_bag
    assert verdict.rig_outcome(report=dict(report, exit_code=7, parked=None,
                                           actuator=None))['park'] == verdict.NOT_PARKED


def test_apply_rig_outweighs_a_pass():
    out = verdict.judge([{'passed': True}], 100, [])
    assert out['verdict'] == verdict.PASSED
    verdict.apply_rig(out, verdict.rig_outcome(statuses(parked=False, actuator='unknown')))
    assert out['verdict'] == verdict.TRIPPED and out['passed'] is False
    assert out['not_parked'] is True
    assert out['tripped'] == ('the rig tripped (stale: load cell sample is 25.0 ms old '
                              '(limit 20.0 ms), t=3.250 s) and NOT parked: actuator position '
                              'unknown')
    lines = verdict.report_lines(out)
    assert lines[0] == '  verdict: TRIPPED (the limit checks alone would pass)'
    assert lines[1].startswith('    tripped: the rig tripped (stale')
    untripped = verdict.apply_rig(verdict.judge([{'passed': True}], 100, []),
                                  verdict.rig_outcome(statuses(trip=None)))
    assert untripped['verdict'] == verdict.PASSED and not untripped['rig']['tripped']


def write_rig_bag(folder, status_list, n=4000, rate=1000.0):
    """Write a rig run's bag: contact force and odometry as the loop records them, rig/status."""
    t = np.arange(n) / rate
    stamp = np.round(t * 1e9).astype(np.int64)
    f = 115.0 + 20.0 * np.sin(2 * np.pi * 1.3 * t)
    x = 250 / 3.6 * t
    with BagWriter(folder) as w:
        w.add_topic('rig/status', 'std_msgs/msg/String')
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('train/odometry', 'nav_msgs/msg/Odometry')
        # Statuses spread over the run, as the phases change (the trip near the end).
        at = np.linspace(0, n - 1, len(status_list)).astype(int)
        forces = cdr.wrench_stamped(stamp, f)
        odo = cdr.odometry(stamp, x, np.full(n, 250 / 3.6))
        k = 0
        for i in range(n):
            while k < len(status_list) and at[k] == i:
                w.write('rig/status', cdr.string(json.dumps(status_list[k])), int(stamp[i]))
                k += 1
            w.write('contact_force', forces[i].tobytes(), int(stamp[i]))
            w.write('train/odometry', odo[i].tobytes(), int(stamp[i]))
    return folder


def analyze(capsys, bag, *extra):
    rc = cli.main(['analyze', str(bag), '--no-progress', '--speed', '250', *extra])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize('parked, actuator, code', [(True, 'parked', 4), (None, None, 4),
                                                    (False, 'unknown', 7)])
def test_analyze_a_tripped_rig_bag(tmp_path, capsys, parked, actuator, code):
    bag = write_rig_bag(tmp_path / 'bag', statuses(parked=parked, actuator=actuator))
    rc, out, err = analyze(capsys, bag, '--json')
    assert rc == code, err
    doc = json.loads(out)
    assert doc['verdict'] == 'tripped' and doc['passed'] is False
    assert doc['rig']['trip'] == STALE and doc['rig']['tripped'] is True
    assert doc['not_parked'] is (code == 7)
    assert f'exit {code}' in err and 'the rig tripped (stale: load cell sample' in err
    rc, out, err = analyze(capsys, bag)
    assert rc == code
    assert '  verdict: TRIPPED' in out
    assert 'tripped: the rig tripped (stale: load cell sample is 25.0 ms old' in out
    if code == 7:
        assert 'NOT parked: actuator position unknown' in out
    elif parked:
        assert 'the rig parked (measured)' in out
    else:
        assert 'does not say whether the park was measured' in out
    # The trip outweighs --strict and --fail-on-limits.
    assert analyze(capsys, bag, '--strict', '--fail-on-limits')[0] == code


def test_analyze_an_untripped_rig_bag(tmp_path, capsys):
    bag = write_rig_bag(tmp_path / 'bag', statuses(trip=None))
    rc, out, err = analyze(capsys, bag, '--json')
    assert rc == 0, err
    doc = json.loads(out)
    assert doc['verdict'] != 'tripped' and doc['rig']['tripped'] is False
    assert 'tripped' not in doc
