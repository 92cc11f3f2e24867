"""The safety envelope trips on each limit; the moves stay inside it."""

import math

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
