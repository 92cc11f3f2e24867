"""The model watch: the online actuator fit, the pantograph check and the degraded bounds.

The bounds come from the sensitivity study of docs/rig.md ("Watching the models"); the
batch tests below re-run its cells at and past each bound on the batch rig loop.
"""

import math

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics.rig import identify, loop, watch

SPEED = 250 / 3.6
#: The actuator of the independent rig emulator of issue 22.
TRUE = {'delay': 3e-3, 'natural_hz': 55.0, 'damping': 0.6}


def true_rig():
    return load_rig('virtual').with_actuator(**TRUE)


@pytest.mark.parametrize('delay, natural_hz, damping', [
    (0.0, 40.0, 0.7), (3e-3, 55.0, 0.6), (4.37e-3, 37.0, 0.3), (2.5e-3, 60.0, 1.3)])
def test_closed_form_response_equals_identify(delay, natural_hz, damping):
    u = identify.chirp(1e-3, 1.0, f1=80.0)
    want = identify.response(u, 1e-3, delay, natural_hz, damping)
    got = watch.response(u, 1e-3, delay, natural_hz, damping)
    assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(want))


def feed(w, u, y, dt, gaps=False):
    """Give the watch the record as the bridge does: each sample, then its answer.

    ``gaps``: every 97th sample is lost (its command is held: the rig took none) and
    every 89th comes twice, as a realtime bridge may see them.
    """
    held = u[0]
    for k in range(len(u)):
        if gaps and k % 97 == 0:
            u[k] = held
            continue
        w.sample(k * dt, y[k])
        if gaps and k % 89 == 0:
            w.sample(k * dt, y[k])
        w.command(k * dt, u[k])  # in effect from this sample on
        held = u[k]


@pytest.mark.parametrize('gaps', [False, True])
def test_the_fit_recovers_a_known_actuator_from_a_chirp(rig, gaps):
    # Told 2 ms / 65 Hz; the actuator is 3.4 ms / 52 Hz (damping as told).
    dt = 1e-3
    told = rig.with_actuator(delay=2e-3, natural_hz=65.0, damping=0.6).actuator
    u = np.concatenate([identify.chirp(dt, 4.0, f1=40.0)] * 2)
    if gaps:
        for k in range(0, len(u), 97):
            u[k] = u[k - 1] if k else u[0]  # a lost sample's command: the one before
    y = identify.response(u, dt, 3.4e-3, 52.0, 0.6)
    w = watch.ActuatorWatch(told, dt)
    feed(w, u, y, dt, gaps)
    assert w.fits >= 14
    assert w.delay == pytest.approx(3.4e-3, abs=0.01e-3)
    assert w.natural_hz == pytest.approx(52.0, rel=0.002)
    assert w.rms_fit < 1e-3 * w.rms_error


def test_the_pantograph_check_reads_its_error_against_s():
    # A 20 % error in phase with a 1 Hz force of s 10 N, plus noise the 20 Hz low-pass
    # removes: 0.2 of s.
    dt = 1e-3
    t = np.arange(20000) * dt
    rng = np.random.default_rng(1)
    force = 120 + 10 * math.sqrt(2) * np.sin(2 * np.pi * t)
    err = 0.2 * (force - 120) + rng.normal(0.0, 0.5, t.size)
    p = watch.PantographWatch(dt)
    for e, f in zip(err, force):
        p.sample(e, f)
    assert p.force_std == pytest.approx(10.0, rel=0.01)
    assert p.relative == pytest.approx(0.2, abs=0.01)


@pytest.fixture(scope='module')
def reference_s():
    return loop.reference(load_pantograph('en50318_reference'), load_catenary('simple'),
                          speed=SPEED)['s']


def batch(told, pantograph_model=None):
    """Run the batch loop: simple, 250 km/h, 'model' predictor, the true rig of issue 22."""
    run = loop.run_loop(load_pantograph('en50318_reference'), load_catenary('simple'), told,
                        speed=SPEED, predictor='model', line_copy=load_catenary('simple'),
                        true_rig=true_rig(), pantograph_model=pantograph_model)
    truth, rep = run.quality('true_force').s, run.quality().s
    return truth, rep, run.extra['watch']


def pct(a, b):
    return 100.0 * (a - b) / b


def test_the_exact_rig_is_not_degraded(reference_s):
    truth, rep, w = batch(true_rig())
    assert abs(pct(truth, reference_s)) < 1.0 and abs(pct(rep, truth)) < 1.0
    assert w['degraded_reasons'] == [], w
    a = w['actuator']
    assert abs(a['median_delay_ms'] - 3.0) < 0.01 and abs(a['median_natural_hz'] - 55) < 0.1
    # The exact model's horizon error is the load cell's noise and the horizon's own
    # prediction error: 0.72 N rms at 20 Hz, 5.7 % of s (12.4 N).
    assert w['pantograph']['relative_error'] < 0.08


def test_a_1_ms_wrong_actuator_is_degraded_with_the_amount(reference_s):
    # The case of issue 22: told 2 ms / 65 Hz for the true 3 ms / 55 Hz; s is far off
    # and nothing trips.
    told = true_rig().with_actuator(delay=2e-3, natural_hz=65.0)
    truth, rep, w = batch(told)
    assert abs(pct(truth, reference_s)) > 5.0 and abs(pct(rep, truth)) > 5.0
    a = w['actuator']
    assert a['median_delay_ms'] == pytest.approx(3.0, abs=0.02)
    assert a['median_natural_hz'] == pytest.approx(55.0, rel=0.005)
    reasons = w['degraded_reasons']
    assert any('delay of 3.00 ms; the rig config states 2.00 ms, off by -1.00 ms' in r
               for r in reasons), reasons
    assert any('natural frequency of 55.0 Hz; the rig config states 65 Hz, off by +18.2%'
               in r for r in reasons), reasons


def test_the_bounds_are_where_s_moves_by_2_percent(reference_s):
    # The bounds of the sensitivity study, pinned: at each bound s moves by less than
    # 2 % and the run is not degraded; just past the delay's, s moves by more than 5 %
    # and the run is degraded.
    assert watch.DELAY_BOUND == 0.1e-3
    assert watch.NATURAL_BOUND == 0.02
    assert watch.PANTOGRAPH_BOUND == 0.35
    at_delay = true_rig().with_actuator(delay=TRUE['delay'] - 0.1e-3)
    at_natural = true_rig().with_actuator(natural_hz=TRUE['natural_hz'] * 0.98)
    for told in (at_delay, at_natural):
        truth, rep, w = batch(told)
        assert abs(pct(truth, reference_s)) < 2.0 and abs(pct(rep, truth)) < 2.0, told.actuator
        assert w['degraded_reasons'] == [], w
    past = true_rig().with_actuator(delay=TRUE['delay'] - 0.15e-3)
    truth, rep, w = batch(past)
    assert abs(pct(truth, reference_s)) > 5.0
    assert any('off by -0.15 ms (beyond 0.1 ms' in r for r in w['degraded_reasons']), w


def test_a_wrong_pantograph_model_is_judged_by_its_error(reference_s):
    # The watch judges the model's prediction over the horizon against the force measured
    # then. With the shipped pinned observer (compensation.head_from_force) a model head
    # half or twice the real one's leaves s within 0.5 % and that error at 6-7 % of s,
    # within the bound (measured +0.0 / +0.1 %, 7.0 / 6.1 %).
    for head in (3.6, 14.4):
        truth, _, w = batch(true_rig(), load_pantograph('en50318_reference',
                                                        {'masses.1': head}))
        assert abs(pct(truth, reference_s)) < 0.5, head
        assert 0.02 < w['pantograph']['relative_error'] < watch.PANTOGRAPH_BOUND, (head, w)
        assert w['degraded_reasons'] == [], w
    # Open-loop (the observer not pinned), the half-mass head moves s by +84 % and its
    # error is 139 % of s: degraded, with the amount.
    truth, _, w = batch(true_rig().with_values(head_from_force=False),
                        load_pantograph('en50318_reference', {'masses.1': 3.6}))
    assert pct(truth, reference_s) > 5.0
    assert w['pantograph']['relative_error'] > watch.PANTOGRAPH_BOUND
    assert [r for r in w['degraded_reasons'] if r.startswith('pantograph model: its force is '
                                                             'off the measured one by')], w


def scattered(told, delays_ms, naturals_hz):
    """Return the report of a watch with the given fits (0.5 s apart, 3 s on from closing)."""
    w = watch.ActuatorWatch(told.actuator, 1e-3)
    w.history = [(3.0 + 0.5 * i, d * 1e-3, f)
                 for i, (d, f) in enumerate(zip(delays_ms, naturals_hz))]
    w.fits = len(w.history)
    return watch.report(w, None, 0.0, w.history[-1][0])


def test_scattered_fits_widen_the_bounds_into_a_note():
    # Issue 22's realtime run, after virtual_rig's fix: the exact rig (5 ms / 40 Hz),
    # the fits scattering by about 0.15 ms and 3 % as the late commands come and go.
    rig = load_rig('virtual')
    rng = np.random.default_rng(3)
    delays = 4.95 + 0.15 * rng.standard_normal(41)
    naturals = 39.1 * (1.0 + 0.035 * rng.standard_normal(41))
    w = scattered(rig, delays, naturals)
    a = w['actuator']
    assert w['degraded_reasons'] == [], w
    assert a['judged_fits'] == 41
    assert a['delay_scatter_ms'] == pytest.approx(0.15, abs=0.05)
    assert a['natural_scatter'] == pytest.approx(0.035, abs=0.012)
    assert len(w['notes']) == 2, w['notes']
    assert w['notes'][0].startswith('actuator model: the delay could not be checked to the '
                                    '0.1 ms its bound needs')
    assert 'natural frequency could not be checked to the 2%' in w['notes'][1]
    # The same scatter about a 1 ms error: past the bound by far more than the scatter.
    w = scattered(rig, delays - 1.0, naturals)
    assert any('off by +1.08 ms' in r and 'its 41 fits scatter by 0.14 ms' in r
               for r in w['degraded_reasons']), w
    # Exact fits (batch): no scatter, no note, no degrade; the bound alone judges.
    w = scattered(rig, [5.0] * 5, [40.0] * 5)
    assert w['degraded_reasons'] == [] and w['notes'] == []
    w = scattered(rig, [5.15] * 5, [40.0] * 5)
    assert len(w['degraded_reasons']) == 1 and w['notes'] == []


def late_loop(told, p_late, echo, seconds=8.0, seed=5, adapt=False):
    """Run the bridge (``taylor``, realtime's ``command_lag`` 1) on the exact virtual rig.

    A command answers each sample and is meant for the rig's next tick; a share
    ``p_late`` of them (random) arrives a tick later: the rig holds the one before,
    or takes the next if it came in time (virtual_rig's newest-by-the-deadline). With
    ``echo`` the bridge takes each state's command echo (the command applied over the
    period it ends), as rig_bridge does from the joint '<joint>/command'. The wire
    moves with a 1.5 and a 7 Hz term, which the fit needs. Returns the watch report.
    """
    from panto_ros.physics.rig.bridge import BridgeCore
    from panto_ros.physics.rig.plant import VirtualRig
    rig = load_rig('virtual')
    dt = 1e-3
    rng = np.random.default_rng(seed)
    virtual = VirtualRig(load_pantograph('en50318_reference'), rig, dt, seed=seed)
    core = BridgeCore(told, dt, predictor='taylor', command_lag=1, adapt_lag=adapt)
    core.configure()
    s = virtual.reset(rig.park)
    while core.phase == 'taring':
        core.on_sample(s.t, s.load_cell, s.z, s.v)
        s = virtual.step(core.next_command())
    s = virtual.reset(0.0)
    core.place(s.z)
    core.phase = 'ready'
    if echo:
        core.echoed(s.t, s.z, s.z)
    core.on_sample(s.t, s.load_cell, s.z, s.v)
    core.close_loop()
    inbox, applied = [], s.z
    for i in range(int(round(seconds / dt))):
        t = i * dt
        w = 2 * math.pi
        zw = 0.01 * math.sin(w * 1.5 * t) + 0.002 * math.sin(w * 7 * t)
        vw = 0.01 * w * 1.5 * math.cos(w * 1.5 * t) + 0.002 * w * 7 * math.cos(w * 7 * t)
        u = core.on_wire(zw, vw, i, i)
        inbox.append((i + 1 + int(rng.random() < p_late), i, u))
        u_read, inbox = loop.newest_arrived(inbox, i)
        applied = applied if u_read is None else u_read
        s = virtual.step(applied)
        if echo:
            core.echoed(s.t, s.z, applied)
        core.on_sample(s.t, s.load_cell, s.z, s.v)
        core.phase = 'running'  # watched only: a wire this simple may touch a limit
    return core.watch_report()


def test_the_echo_times_late_commands_exactly():
    # The exact rig with a third of the commands a tick late, at random (a realtime run
    # on this host: 33-44 %). Timed by the echo the watch reads the rig as it is;
    # timed by the sends it reads the lateness as a slower actuator and degrades.
    rig = load_rig('virtual')
    w = late_loop(rig, 0.35, echo=True)
    a, lat = w['actuator'], w['command_latency']
    assert a['command_timing'] == 'echo'
    assert a['median_delay_ms'] == pytest.approx(5.0, abs=0.01), a
    assert a['median_natural_hz'] == pytest.approx(40.0, rel=0.002), a
    assert w['degraded_reasons'] == [] and w['notes'] == [], w
    assert lat['late_fraction'] == pytest.approx(0.35, abs=0.03), lat
    # A late command is superseded when the next came in time (8000 p (1 - p) = 1820),
    # else it acts a tick late (8000 p^2 = 980).
    assert lat['p50_ticks'] == 1 and lat['max_ticks'] == 2, lat
    assert lat['superseded'] == pytest.approx(1820, rel=0.08), lat
    assert lat['ticks']['2'] == pytest.approx(980, rel=0.1), lat
    assert lat['unmatched_echoes'] <= 1, lat
    w = late_loop(rig, 0.35, echo=False)
    a = w['actuator']
    assert a['command_timing'] == 'sends' and w['command_latency'] is None
    # Measured: 5.09 ms, 38.2 Hz (off by +4.8 %): a false alarm on the actuator model.
    assert a['median_delay_ms'] > 5.05 and a['median_natural_hz'] < 39.0, a
    assert any(r.startswith('actuator model') for r in w['degraded_reasons']), w


def test_a_1_ms_wrong_actuator_is_degraded_with_the_echo():
    # Told 4 ms for the 5 ms rig: the echo's exact timing leaves the error as it is.
    told = load_rig('virtual').with_actuator(delay=4e-3)
    w = late_loop(told, 0.35, echo=True)
    a = w['actuator']
    assert a['median_delay_ms'] == pytest.approx(5.0, abs=0.02), a  # measured 4.99 ms
    assert a['config_delay_error_ms'] == pytest.approx(-1.0, abs=0.02), a
    assert any(r.startswith('actuator model: the segment follows the commands with a delay '
                            'of 4.99 ms; the rig config states 4.00 ms, off by -0.99 ms')
               for r in w['degraded_reasons']), w
    assert not any(r.startswith('commands late') for r in w['degraded_reasons']), w


def test_late_commands_past_the_bound_degrade_as_the_computers():
    # Past LATE_BOUND (the batch loop: 50 % late moved the reported s by +3 %) the run
    # is degraded for the lateness, which the reason puts on the computer; the
    # actuator model, timed by the echo, is not blamed.
    assert watch.LATE_BOUND == 0.4
    w = late_loop(load_rig('virtual'), 0.55, echo=True, seconds=5.0)
    reasons = w['degraded_reasons']
    assert len(reasons) == 1, reasons
    assert reasons[0].startswith('commands late: 5') and 'this computer answered' in reasons[0]


def test_the_lag_adopted_is_the_median_of_each_second():
    # Every command a tick late: after the first second's 1000 the bridge counts on 2
    # ticks, once, and the lateness is judged against that; with a third late at
    # random the median stays 1 and nothing changes. A median past LAG_MAX is not
    # followed (the computer is too slow for the loop) and stays judged late.
    w = late_loop(load_rig('virtual'), 1.0, echo=True, seconds=5.0, adapt=True)
    lat = w['command_latency']
    assert [(c['from_ticks'], c['to_ticks']) for c in lat['lag_changes']] == [(1, 2)], lat
    assert lat['lag_changes'][0]['t_s'] == pytest.approx(1.0, abs=0.01)
    assert lat['on_time_ticks'] == 2 and lat['late_fraction'] == 0.0, lat
    assert not [r for r in w['degraded_reasons'] if r.startswith('commands late')], w
    lat = late_loop(load_rig('virtual'), 0.35, echo=True, seconds=5.0,
                    adapt=True)['command_latency']
    assert lat['lag_changes'] == [] and lat['on_time_ticks'] == 1, lat
    assert watch.LAG_MAX == 3
    lat = watch.CommandLatency(1e-3, 1, adapting=True)
    for k in range(1000):
        lat.sent(k * 1e-3, float(k))
        lat.echo((k + 6) * 1e-3, float(k))  # acts from k + 5
    assert lat.block_median(1000) == 5 and lat.block_median(1000) is None
    from panto_ros.physics.rig.bridge import BridgeCore
    core = BridgeCore(load_rig('virtual'), 1e-3, predictor='taylor', command_lag=1,
                      adapt_lag=True)
    horizon = core.compensator.horizon
    for k in range(1000):
        core.command_latency.sent(k * 1e-3, float(k))
        core.command_latency.echo((k + 6) * 1e-3, float(k))
    core._adapt_lag(1.0)
    assert core.command_lag == 1 and core.compensator.horizon == horizon


def test_late_commands_leave_the_pantograph_model_unjudged():
    # In realtime with nearly every command a tick late the exact pantograph model read
    # 36-41 % of s (past its 35 % bound), 6-7 % once the compensation counted on the
    # latency: the lateness degrades the run, the model gets a note, not the blame.
    dt = 1e-3
    rig = load_rig('virtual')
    act = watch.ActuatorWatch(rig.actuator, dt)
    pan = watch.PantographWatch(dt)
    t = np.arange(5000) * dt
    for e, f in zip(0.4 * 10 * np.sin(2 * np.pi * t), 120 + 10 * np.sin(2 * np.pi * t)):
        pan.sample(e, f)
    assert pan.relative > watch.PANTOGRAPH_BOUND
    lat = watch.CommandLatency(dt, 1)
    for k in range(2000):
        lat.sent(k * dt, float(k))
        lat.echo((k + 3) * dt, float(k))  # acts from k + 2: a tick late
    assert lat.late_fraction == 1.0 and lat.as_dict()['p50_ticks'] == 2
    w = watch.report(act, pan, 0.0, 5.0, latency=lat)
    assert len(w['degraded_reasons']) == 1, w
    assert w['degraded_reasons'][0].startswith('commands late: 100.0%')
    assert "rig_bridge's command_lag 2 makes the compensation count on it" \
        in w['degraded_reasons'][0]
    assert any(n.startswith('pantograph model: its force is off') and 'not judged' in n
               for n in w['notes']), w['notes']
    # In time, the same error degrades the run as the model's.
    lat = watch.CommandLatency(dt, 1)
    for k in range(2000):
        lat.sent(k * dt, float(k))
        lat.echo((k + 2) * dt, float(k))
    w = watch.report(act, pan, 0.0, 5.0, latency=lat)
    assert lat.late_fraction == 0.0
    assert [r for r in w['degraded_reasons'] if r.startswith('pantograph model')], w


def test_the_same_command_sent_twice_is_applied_not_superseded():
    lat = watch.CommandLatency(1e-3, 0)
    for k, u in enumerate([1.0, 2.0, 2.0, 2.0, 3.0]):
        lat.sent(k * 1e-3, u)
        lat.echo((k + 1) * 1e-3, u)
    assert lat.applied == 5 and lat.superseded == 0 and lat.late == 0, lat.as_dict()
