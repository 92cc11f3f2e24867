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
