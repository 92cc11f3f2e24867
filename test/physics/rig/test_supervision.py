"""The bridge's checks of the hardware, without ROS: issue 21's faults on the pure core."""

import math

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.bridge import BridgeCore
from panto_ros.physics.rig.envelope import Move, Trip
from panto_ros.physics.rig.plant import VirtualRig
from panto_ros.physics.rig.supervision import (
    SHAPE_MARGIN,
    ApproachCheck,
    CommandShaper,
    FollowMonitor,
    ParkCheck,
    RigClock,
)

DT = 1e-3


@pytest.fixture(scope='module')
def rig():
    return load_rig('virtual')


def test_the_shaper_leaves_a_wire_like_trajectory_alone():
    # The wire at 250 km/h: about +/-30 mm at a span's 1.2 Hz and a 10 Hz ripple.
    sh = CommandShaper(0.8, 300.0, DT)
    t = np.arange(2000) * DT
    target = (0.03 * (1 - np.cos(2 * np.pi * 1.2 * t))
              + 0.002 * (1 - np.cos(2 * np.pi * 10 * t)))
    sh.reset(target[0])
    out = np.array([sh(x, now=k * DT) for k, x in enumerate(target)])
    assert sh.limited == 0
    assert np.max(np.abs(out - target)) < 1e-12


def test_the_shaper_turns_a_step_into_a_bounded_ramp():
    sh = CommandShaper(0.8, 300.0, DT)
    sh.reset(0.0)
    out = np.array([0.0] + [sh(0.05) for _ in range(400)])
    v = np.diff(out) / DT
    a = np.diff(v) / DT
    assert np.max(np.abs(v)) <= SHAPE_MARGIN * 0.8 + 1e-9
    assert np.max(np.abs(a)) <= SHAPE_MARGIN * 300.0 + 1e-6
    assert out[-1] == pytest.approx(0.05, abs=1e-9)  # arrives, with no real overshoot
    assert np.max(out) <= 0.05 + 5e-5


def test_a_burst_of_commands_moves_no_further_than_one():
    # A backlog taken after a stall: 30 commands within a millisecond of the bridge's
    # clock. The hardware applies the newest, which must be one period's travel away.
    sh = CommandShaper(0.8, 300.0, DT)
    sh.reset(0.0)
    sh(0.0, now=0.0)
    burst = [sh(0.1, now=1.0 + 1e-5 * k) for k in range(30)]
    # One period's travel, plus what the budget regains over the burst's 0.29 ms.
    assert burst[-1] <= SHAPE_MARGIN * 0.8 * (DT + 29e-5) * 1.0001
    # ... and without the clock (lockstep, one command a period) it ramps as usual.
    free = CommandShaper(0.8, 300.0, DT)
    free.reset(0.0)
    assert [free(0.1) for _ in range(30)][-1] > 10 * SHAPE_MARGIN * 0.8 * DT


def test_move_on_the_callers_clock_runs_on_when_samples_stop():
    # Called once a period (the timer, whatever the samples do), the move runs on.
    m = Move(0.03, 0.15, 0.05, DT, hold=0.2)
    assert m.at(100.0) == pytest.approx(0.03)
    zs = [m.at(100.0 + k * DT) for k in range(1, 1001)]
    assert zs[199] == pytest.approx(0.03)        # still holding at 100.2 s
    z = zs[-1]                                   # 0.8 s of travel at up to 0.05 m/s
    assert 0.03 + 0.05 * 0.7 < z <= 0.03 + 0.05 * 0.8 + 1e-9
    assert not m.done
    # A stall of the caller pauses it: the next call is at most CATCH_UP periods on,
    # not the stall's length (which the shaper would then catch up at its full speed).
    after = m.at(101.0 + 0.3)
    assert 0.0 < after - z <= 0.05 * Move.CATCH_UP * DT + 1e-12
    for k in range(1, 5000):
        last = m.at(101.3 + k * DT)
    assert last == pytest.approx(0.15) and m.done


def _follow_run(rig, stuck_at=None, model_rig=None, n=3000):
    """Run the virtual rig's actuator under a moving command, watched on ``model_rig``."""
    from panto_ros.physics.rig.actuator import Actuator
    act = Actuator(rig.actuator, DT / 4)
    act.reset(0.0)
    mon = FollowMonitor(model_rig or rig, DT)
    mon.start(0.0, 0.0)
    for k in range(1, n):
        t = k * DT
        u = 0.03 * math.sin(2 * math.pi * 1.2 * t)
        act.command(t, u)
        mon.command(t, u)
        for _ in range(4):
            act.substep()
        if stuck_at is None or t < stuck_at:
            z = act.z
        hit = mon.check(act.t, z)
        if hit is not None:
            return t, hit, mon
    return None, None, mon


def test_a_following_actuator_does_not_trip_even_misidentified(rig):
    t, hit, mon = _follow_run(rig)
    assert hit is None and mon.max_error < 1e-4
    # Identified at 2 ms / 65 Hz for the true 5 ms / 40 Hz: inside the 5 mm tolerance.
    wrong = rig.with_actuator(delay=0.002, natural_hz=65.0)
    t, hit, mon = _follow_run(rig, model_rig=wrong)
    assert hit is None, hit
    assert mon.max_error < 0.5 * rig.limits.follow_error


def test_a_stuck_actuator_trips_not_following(rig):
    t, hit, mon = _follow_run(rig, stuck_at=0.5)
    assert hit is not None
    err, lasted = hit
    assert abs(err) > rig.limits.follow_error and lasted >= rig.limits.follow_time
    assert t - 0.5 < 0.5  # within half a second of the actuator sticking


def test_the_approach_check_refuses_a_reversed_load_cell(rig):
    chk = ApproachCheck(rig)
    reasons = [chk.sample(0.1 - 1e-4 * k, -min(120.0, 20.0 * k)) for k in range(20)]
    why = next(r for r in reasons if r)
    assert 'reversed' in why


@pytest.mark.parametrize('f0, match', [
    (0.3, 'no contact'), (360.0, 'limit'), (-50.0, 'no contact')])
def test_the_approach_check_refuses_an_implausible_t0_force(rig, f0, match):
    chk = ApproachCheck(rig)
    for k in range(100):
        assert chk.sample(0.15 - 1e-3 * k, 0.0) is None
    assert match in chk.judge(f0)


def test_the_approach_check_takes_a_rise_and_reports_its_stiffness(rig):
    chk = ApproachCheck(rig)
    # Clear for 50 mm, then 120 N over 10 mm of descent (12 kN/m), then flat.
    for k in range(1500):
        d = 1e-4 * k
        f = 0.0 if d < 0.05 else min(120.0, 12000.0 * (d - 0.05))
        assert chk.sample(0.15 - d, f) is None
    assert chk.judge(120.0) is None
    assert chk.stiffness == pytest.approx(12000.0, rel=0.05)
    assert chk.contact_descent == pytest.approx(0.05 + 0.2 * 0.01, abs=2e-4)
    # A force that never rose with the descent (present from the start) is refused.
    stuck = ApproachCheck(rig)
    for k in range(100):
        stuck.sample(0.15 - 1e-3 * k, 120.0)
    assert 'at park' in stuck.judge(120.0)


def test_a_park_is_confirmed_only_by_measurement_in_time(rig):
    chk = ParkCheck(rig)
    chk.asked(10.0)
    chk.observe(rig.park + 0.01, 0.0, 10.1, 10.1)   # not there yet
    assert chk.confirmed is None and not chk.overdue(10.5)
    chk.observe(rig.park + 0.001, 0.0, 10.6, 10.6)
    assert chk.confirmed is not None and not chk.overdue(99.0)
    late = ParkCheck(rig)
    late.asked(10.0)
    late.observe(rig.park, 0.0, 9.0, 9.0)           # sampled before the ask: no proof
    assert late.confirmed is None
    assert late.overdue(10.0 + rig.limits.park_timeout + 0.01)
    late.observe(rig.park, 0.0, 20.0, 20.0)         # too late: it stays failed
    assert late.failed and late.confirmed is None


# --- the core against the virtual rig with faults -----------------------------------

def _session(rig, fault=None, steps=1500):
    """Run the procedure of ``loop.session`` (lockstep order), a fault, then the end.

    ``sign_flip``: the load cell reads reversed from the start. ``stuck``: 500 steps into
    the closed loop the actuator stops following (it is held where it is). After
    ``steps`` closed-loop steps the bridge ramps out; the run goes on until the park is
    confirmed (and the drift read) or has failed. Returns the core, the largest true
    force and the closed-loop steps run.
    """
    from panto_ros.physics.rig.loop import CatenarySide, _model_of
    pantograph = load_pantograph('en50318_reference')
    speed = 250 / 3.6
    pantograph.set_speed(speed)
    virtual = VirtualRig(pantograph, rig, DT, contact=PenaltyContact(), seed=1)
    # The shipped rig's 'model' predictor, as loop.session runs it.
    core = BridgeCore(rig, DT, speed=speed, catenary=load_catenary('simple'),
                      contact=PenaltyContact(),
                      pantograph=_model_of(pantograph, None, speed, 'model'))
    line = CatenarySide(load_catenary('simple'), speed, DT, 0.0, ramp=rig.speed_ramp)
    flip = -1.0 if fault == 'sign_flip' else 1.0
    core.configure()
    virtual.reset(rig.park)
    s = virtual.step(core.next_command())
    fmax, n, u, zw, vw, held = 0.0, 0, None, None, None, None
    for _ in range(100000):
        fmax = max(fmax, s.contact_force)
        f = core.on_sample(s.t, flip * s.load_cell, s.z, s.v, now=s.t)
        core.supervise(s.t)
        if core.ending and (core.park_failed or (core.parked_measured and core.drift_done)):
            break
        if core.phase == 'inactive' and not core.ending:
            core.activate(s.z)
        if core.phase == 'ready' and core.repositioned:
            core.close_loop()
            zw, vw = core.t0_wire
        elif core.phase == 'ready':
            core.sent(0, core.t0_force)
            zw, vw = line.start(core.t0_force)
            core.on_t0_wire(zw, vw)
        if core.phase == 'running':
            if u is not None:
                n += 1
                core.sent(n, f)
                zw, vw = line.advance(f)
            if n >= steps:
                core.deactivate(core.command)
                u = core.next_command()
            else:
                u = core.on_wire(zw, vw, n, n)
        else:
            u = core.next_command()
        if fault == 'stuck' and n >= 500:
            held = s.z if held is None else held
            u = held
        s = virtual.step(u)
    return core, fmax, n


def test_a_clean_session_parks_measured_and_reads_no_drift(rig):
    core, fmax, n = _session(rig)
    assert core.trip is None, core.trip
    assert n == 1500
    assert core.parked_measured and not core.park_failed
    assert abs(core.offset_drift) < rig.limits.offset_drift * core.t0_force
    assert core.approach_check.stiffness > 0
    assert fmax < rig.limits.force_max


def test_a_reversed_load_cell_never_closes_the_loop(rig):
    core, fmax, n = _session(rig, fault='sign_flip')
    assert core.trip is not None and core.trip.code == 'load_cell_implausible', core.trip
    assert 'reversed' in core.trip.reason
    assert n == 0 and core.parked_measured
    assert fmax < rig.limits.force_max


def test_a_stuck_actuator_in_the_loop_trips_and_its_park_fails(rig):
    core, fmax, n = _session(rig, fault='stuck')
    # Stuck where the wire moved less than the 5 mm tolerance, it is seen at the latest
    # when the ramp out moves the command away (the rig reported it parked).
    assert core.trip is not None and core.trip.code == 'not_following', core.trip
    assert 'does not follow' in core.trip.reason
    # Still stuck: the park cannot be confirmed, so the actuator position is unknown.
    assert core.park_failed and not core.parked_measured
    assert fmax < rig.limits.force_max


def test_a_trip_parks_on_the_clock_when_no_sample_comes(rig):
    core = BridgeCore(rig, DT, predictor='none', clocked=True)
    core.configure()
    core.on_sample(0.0, 0.0, rig.park, 0.0)
    core.place(0.03)
    core.phase = 'running'
    core.trip_now(Trip('stale', 'load cell sample is 25 ms old', 1.0), 0.03)
    # No sample at all from now on: only the clock advances the park.
    out = [core.next_command(100.0 + k * DT) for k in range(5000)]
    assert core.parked and out[-1] == pytest.approx(rig.park)
    v = np.diff(out) / DT
    assert np.max(np.abs(v)) <= rig.park_velocity * 1.0001
    # The command reached park, but nothing measured it: after the timeout the park
    # has failed and the actuator position is unknown.
    core.supervise(105.0)
    assert not core.park_failed
    core.supervise(105.0 + rig.limits.park_timeout + 0.01)
    assert core.park_failed and not core.parked_measured





def test_a_command_sent_late_is_dated_when_sent(rig):
    # The samples stopped at 1.0 s and the bridge's timer carries the move on at 1.2 s
    # (rig time, the node's estimate): the actuator models (the follow check's and the
    # inertia estimate's) take the command from 1.2 s, when the rig gets it, not from
    # one period after the last sample, which would run them ahead of the segment.
    core = BridgeCore(rig, DT, predictor='none', clocked=True, command_lag=1)
    core.configure()
    for k in range(rig.tare_samples):
        core.on_sample(k * DT, 0.0, rig.park, 0.0, now=k * DT)
    core.activate(rig.park)
    core.on_sample(1.0, 0.0, rig.park, 0.0, now=1.0)
    core.clock, core.rig_now = 1.0, 1.0
    core.next_command(1.0)
    assert core.follow.model._times[-1] == pytest.approx(1.0 + DT)  # on time: one period
    core.clock, core.rig_now = 1.2, 1.2
    core.next_command(1.2)
    assert core.follow.model._times[-1] == pytest.approx(1.2)
    assert core.estimator.model._times[-1] == pytest.approx(1.2)
    # An estimate that goes back in time never reorders the command history.
    core.clock, core.rig_now = 1.21, 1.1
    core.next_command(1.21)
    assert core.follow.model._times[-1] == pytest.approx(1.2)


def test_a_backlog_taken_after_a_stall_is_known_for_old():
    # On time: stamps 1 ms apart, taken 0.3 ms after (+-0.2 ms jitter). Then the caller
    # stalls 170 ms and takes the 170 samples sent meanwhile 0.1 ms apart.
    rng = np.random.default_rng(0)
    clock = RigClock(0.5)
    offset = 100.0  # rig time minus the caller's clock
    for k in range(2000):
        clock.sample(k * DT, k * DT - offset + 3e-4 + rng.uniform(-2e-4, 2e-4))
    assert clock.offset == pytest.approx(offset - 1e-4, abs=2e-5)
    resumed = 2000 * DT - offset + 0.170
    ages = []
    for i in range(170):
        stamp, taken = (2000 + i) * DT, resumed + i * 1e-4
        clock.sample(stamp, taken)
        ages.append(clock.now(taken) - stamp)
    # Each is as old as it is (less the 0.1 ms transport of the freshest), not fresh:
    # judged sample to sample, every one after the first looked on time.
    expected = [0.170 + i * 1e-4 - i * DT - 1e-4 for i in range(170)]
    assert np.allclose(ages, expected, atol=3e-4)
    assert min(ages[:160]) > 0.005  # older than the bridge's backlog bound (5 periods)


def test_the_rig_clock_follows_a_rig_whose_time_paused_within_its_window():
    clock = RigClock(0.5)
    for k in range(1000):
        clock.sample(k * DT, k * DT + 3e-4)
    # The rig's time paused 150 ms: its stamps now run 150 ms behind the caller's clock.
    for k in range(1000, 1100):
        clock.sample(k * DT, k * DT + 0.150 + 3e-4)
    assert clock.offset == pytest.approx(-3e-4, abs=1e-9)  # within the window: the old
    for k in range(1100, 1400):
        clock.sample(k * DT, k * DT + 0.150 + 3e-4)
    assert clock.offset == pytest.approx(-0.1503, abs=1e-9)
    assert RigClock().now(1.0) is None
