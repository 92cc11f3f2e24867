"""The safety envelope trips on each limit; the moves stay inside it."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from panto_ros.physics.rig.envelope import Envelope, Move

OK = dict(z=0.0, v=0.0, a=0.0, force=120.0)


@pytest.fixture
def env(rig):
    return Envelope(rig.limits)


@pytest.mark.parametrize('change, code', [
    ({'z': 0.25}, 'stroke'),
    ({'z': -0.16}, 'stroke'),
    ({'v': 0.81}, 'velocity'),
    ({'v': -0.81}, 'velocity'),
    ({'a': 301.0}, 'acceleration'),
    ({'z': math.nan}, 'nan_input'),
    ({'force': math.inf}, 'nan_input'),
])
def test_instant_limits(env, change, code):
    assert env.check(0.0, **OK) is None
    trip = env.check(0.001, **{**OK, **change})
    assert trip is not None and trip.code == code, trip
    assert trip.reason


def test_force_over_limit_trips_only_after_the_time(env, rig):
    lim = rig.limits
    t = 0.0
    while t < lim.force_time - 0.0015:
        assert env.check(t, **{**OK, 'force': lim.force_max + 1}) is None
        t += 0.001
    assert env.check(t + 0.002, **{**OK, 'force': lim.force_max + 1}).code == 'force'
    env.reset()
    # Dropping below the limit restarts the timer.
    assert env.check(0.0, **{**OK, 'force': lim.force_max + 1}) is None
    assert env.check(0.04, **OK) is None
    assert env.check(0.06, **{**OK, 'force': lim.force_max + 1}) is None


def test_loss_of_contact_only_while_the_loop_is_closed(env, rig):
    lim = rig.limits
    assert env.check(0.0, **{**OK, 'force': 0.0}, contact_checks=False) is None
    assert env.check(1.0, **{**OK, 'force': 0.0}, contact_checks=False) is None
    assert env.check(1.0, **{**OK, 'force': 0.0}) is None
    assert env.check(1.0 + lim.contact_loss_time * 0.9, **{**OK, 'force': 0.0}) is None
    trip = env.check(1.0 + lim.contact_loss_time * 1.01, **{**OK, 'force': 0.0})
    assert trip.code == 'contact_loss'


def test_stale_samples_trip(env, rig):
    assert env.check(0.0, **OK, ages={'load cell': rig.limits.stale_s * 0.5}) is None
    trip = env.check(0.0, **OK, ages={'actuator state': rig.limits.stale_s * 1.5})
    assert trip.code == 'stale' and 'actuator state' in trip.reason


def test_limits_are_read_only(env):
    with pytest.raises(AttributeError):
        env.limits = None
    with pytest.raises(AttributeError):
        env.limits.force_max = 1e9


@pytest.mark.parametrize('start, target, hold', [(0.15, 0.0, 0.0), (0.0, 0.15, 0.2),
                                                 (0.0, 0.0001, 0.0)])
def test_move_holds_then_reaches_target_within_velocity(start, target, hold):
    dt, v = 1e-3, 0.05
    m = Move(start, target, v, dt, hold=hold)
    pos = [start]
    while not m.done:
        pos.append(m.next())
    steps = [abs(b - a) / dt for a, b in zip(pos, pos[1:])]
    assert max(steps) <= v * (1 + 1e-9)
    assert pos[-1] == pytest.approx(target, abs=1e-12)
    assert all(p == start for p in pos[:int(hold / dt)])


# --- contact chatter: a loop oscillating through losses of contact -------------------------

def _run(env, samples, contact_checks=True):
    """Feed (t, force) samples; return the first trip."""
    for t, f in samples:
        trip = env.check(t, **{**OK, 'force': f}, contact_checks=contact_checks)
        if trip is not None:
            return trip
    return None


def test_contact_chatter_trips_at_the_third_loss_within_the_window(env, rig):
    lim = rig.limits
    assert (lim.chatter_count, lim.chatter_window) == (3, 0.25)
    # 22 Hz, each cycle 20 ms of contact up to 300 N then 25 ms lost (as measured).
    t = [0.002 + i * 0.001 for i in range(400)]  # from contact
    force = [300.0 * max(0.0, math.sin(2 * math.pi * 22 * x)) for x in t]
    trip = _run(env, zip(t, force))
    assert trip is not None and trip.code == 'contact_chatter', trip
    # The losses start at 1/44 s + k/22 s: the third at 2/22 s after the first.
    first = 1 / 44
    assert trip.t == pytest.approx(first + 2 / 22, abs=0.0015), trip
    assert 'contact lost 3 times within 91 ms (measured force below 1 N, about 22 Hz' \
        in trip.reason, trip.reason
    env.reset()
    assert _run(env, zip(t, force), contact_checks=False) is None  # loop open: not checked


def test_noise_about_zero_in_one_loss_and_isolated_bounces_do_not_trip(env, rig):
    # One 80 ms loss whose reading jitters around contact_min counts once.
    noisy = [(i * 0.001, 0.0 if i % 2 else 2.0) for i in range(80)]
    assert _run(env, noisy) is None
    # Then a bounce (a second loss) and contact again: two losses, no trip.
    land = [(0.08 + i * 0.001, 150.0) for i in range(20)]
    bounce = [(0.1 + i * 0.001, 0.0) for i in range(10)]
    after = [(0.11 + i * 0.001, 150.0) for i in range(300)]
    assert _run(env, land + bounce + after) is None
    # A third loss after the window has passed the first two: no trip either.
    assert _run(env, [(0.5, 0.0), (0.51, 150.0)]) is None


def test_chatter_trips_the_measured_oscillation_before_its_landings_pass_the_limit(env, rig):
    """The stall-fault run in which the true force reached 479 N (chatter_run.txt).

    The envelope sees the bridge's force; the true force comes from virtual_rig. The
    trip has to come while every true landing so far is still below force_max, and
    force_time alone never tripped in that run.
    """
    data = np.loadtxt(Path(__file__).with_name('chatter_run.txt'))
    t, bridge, truth = data.T
    assert truth.max() > 470.0  # the recorded run went past the limit
    trip = _run(env, zip(t, bridge))
    assert trip is not None and trip.code == 'contact_chatter', trip
    before = truth[t <= trip.t]
    assert before.max() < rig.limits.force_max, before.max()
    assert trip.t == pytest.approx(3.394, abs=0.002), trip
    # Without the chatter check (count beyond reach) the envelope would not trip at all.
    no_chatter = Envelope(dataclasses.replace(rig.limits, chatter_count=10 ** 6))
    assert _run(no_chatter, zip(t, bridge)) is None
