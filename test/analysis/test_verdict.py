"""The verdict rules (panto_ros.analysis.verdict) as pure data: reasons, notes, judge."""

from panto_ros.analysis import verdict

PASS = [{'passed': True}, {'passed': True}]


def test_healthy_realtime_run_passes():
    loop = {'mode': 'realtime', 'ticks': '10000', 'overruns': '5', 'watchdog_trips': '0',
            'slips': '0', 'steps': '10000', 'scheduling': 'SCHED_FIFO 11', 'final': 'True'}
    reasons, notes = verdict.loop_reasons(loop)
    more, _ = verdict.line_reasons({'gaps': '0', 'restarts': '0'})
    reasons += more + verdict.sample_reasons(10000, 10001, 10000, 'quality_monitor')
    assert reasons == [] and notes == []
    out = verdict.judge(PASS, 2000, reasons)
    assert out == {'verdict': 'passed', 'passed': True, 'degraded': False, 'reasons': [],
                   'checks_passed': True}


def test_each_fault_is_a_reason_and_passed_is_false():
    loop = {'mode': 'realtime', 'ticks': 1000, 'overruns': 11, 'watchdog_trips': 2,
            'stale_ticks': 40, 'slips': 1, 'bad_wire': 3, 'scheduling': 'normal'}
    reasons, _ = verdict.loop_reasons(loop)
    assert reasons == [
        'watchdog tripped 2 time(s): 40 ticks ran on a stale wire state',
        '11 of 1000 ticks overran (1.10 % > 1 %)',
        'the loop slipped 1 time(s) (fell behind its schedule and dropped the backlog)',
        '3 unusable wire states ignored by pantograph_sim']
    line, _ = verdict.line_reasons({'gaps': '7', 'restarts': '1', 'foreign': 'x'})
    assert line == ['7 steps bridged by the catenary over lost contact_force samples',
                    '1 restarts of the line (contact_force at t0 again)', 'catenary: x']
    lost = verdict.sample_reasons(100, 90, 101, 'bag')
    assert lost == ['bag: 11 of 101 contact_force samples lost',
                    'bag: 1 more train/odometry samples than the 100 steps (another run on '
                    'the domain?)']
    out = verdict.judge(PASS, 2000, reasons + line + lost)
    assert out['verdict'] == 'degraded' and out['passed'] is False
    assert out['degraded'] is True and out['checks_passed'] is True
    # Without SCHED_FIFO the report says so when there are losses, not otherwise.
    assert 'normal scheduling' in verdict.scheduling_note(loop, reasons)[0]
    assert verdict.scheduling_note(loop, []) == []
    assert verdict.scheduling_note({**loop, 'scheduling': 'SCHED_FIFO 11'}, reasons) == []


def test_overruns_at_the_limit_and_lockstep_watchdog_are_not_reasons():
    at = {'mode': 'realtime', 'ticks': 1000, 'overruns': 10}  # exactly 1 %
    assert verdict.loop_reasons(at) == ([], [])
    reasons, notes = verdict.loop_reasons({'mode': 'lockstep', 'watchdog_trips': 1})
    assert reasons == [] and 'the data are unaffected' in notes[0]


def test_failed_and_no_data():
    assert verdict.judge([{'passed': True}, {'passed': False}], 10, [])['verdict'] == 'failed'
    nodata = verdict.judge([], 0, ['bag: 5 of 5 contact_force samples lost'])
    assert nodata['verdict'] == 'no data' and nodata['passed'] is False


def _part(v, reasons=(), checks=True):
    return {'verdict': v, 'reasons': list(reasons), 'checks_passed': checks}


def test_a_run_of_several_pantographs_passes_only_when_every_one_passes():
    both = verdict.combine([_part('passed'), _part('passed')])
    assert both['verdict'] == 'passed' and both['passed'] is True
    assert both['run_notes'][-1].endswith('pantograph 1 passed, pantograph 2 passed')
    # The trailing pantograph fails where the leading one passes: the run fails.
    trailing = verdict.combine([_part('passed'), _part('failed', checks=False)])
    assert trailing['verdict'] == 'failed' and trailing['passed'] is False
    assert trailing['checks_passed'] is False and trailing['degraded'] is False
    # A trailing pantograph that never reached the evaluation window: not judged.
    short = verdict.combine([_part('passed'), _part('no data', checks=False)])
    assert short['verdict'] == 'no data' and short['passed'] is False
    # One degraded pantograph makes the run degraded, its reasons named.
    bad = verdict.combine([_part('failed', checks=False),
                           _part('degraded', ['watchdog tripped 1 time(s)'])])
    assert bad['verdict'] == 'degraded' and bad['degraded'] is True
    assert bad['reasons'] == ['pantograph 2: watchdog tripped 1 time(s)']
    # A pantograph whose monitor wrote no report is no data, and said so.
    lost = verdict.combine([_part('passed'), None])
    assert lost['verdict'] == 'no data'
    assert 'pantograph 2: no quality report' in lost['run_notes']


def test_each_pantograph_is_judged_on_its_own_loop_figures():
    # N pantographs share /diagnostics: a monitor in /pantograph_2 keeps only its own
    # pantograph_sim's loop status (the names carry the node's path), and the one line's.
    assert verdict.peer_key('pantograph_sim: loop') == 'loop'
    assert verdict.peer_key('pantograph_sim: loop', '/') == 'loop'
    assert verdict.peer_key('pantograph_2/pantograph_sim: loop', '/pantograph_2') == 'loop'
    assert verdict.peer_key('pantograph_1/pantograph_sim: loop', '/pantograph_2') is None
    assert verdict.peer_key('pantograph_2/pantograph_sim: loop') is None
    assert verdict.peer_key('catenary: line', '/pantograph_2') == 'line'
    assert verdict.peer_key('quality_monitor: current collection') is None
    from panto_ros.analysis.analyze import force_namespace
    assert force_namespace('/pantograph_2/contact_force') == 'pantograph_2'
    assert force_namespace('contact_force') == ''
    assert force_namespace('/rig/load_cell') == ''
