"""The analyses of paper 000 (panto_ros.validation.metro_analyses) on the metro model."""

import math

import numpy as np
import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.integrate import rk4_step
from panto_ros.validation import metro_analyses as analyses


@pytest.fixture(scope='module')
def red():
    return load_pantograph('metro_multibody')


@pytest.fixture(scope='module')
def cart():
    return load_pantograph('metro_multibody', {'formulation': 'cartesian'})


def test_kinematics_velocity_and_acceleration_from_constraints(red):
    k = analyses.kinematics(red, omega_deg=1.0, t_end=30.0, dt=1.0)
    w = math.radians(1.0)
    for i in (3, 17, 29):
        s = red.fk.solve(k['theta'][i])
        assert k['vx4'][i] == pytest.approx(s['dg'][0] * w, rel=1e-9)
        assert k['vy4'][i] == pytest.approx(s['dg'][1] * w, rel=1e-9)
        assert k['ax4'][i] == pytest.approx(s['ddg'][0] * w * w, rel=1e-7)
    assert np.max(k['residual']) < 1e-12
    # lifting: the head rises monotonically with the drive of NOTES.md
    assert np.all(np.diff(k['y4']) > 0)


def test_s_curve(red):
    k = analyses.kinematics(red)
    assert len(k['turning_x']) == 2
    assert k['turning_x'][0] < k['x4'][0] and k['x4'][-1] < k['turning_x'][1]
    assert 0.9 * 29.37e-3 <= k['s_amplitude'] <= 1.1 * 29.37e-3


def test_same_trajectory_reduced_and_first_kind_lagrange(red, cart):
    a = analyses.step_lift(red, t_end=1.0, record_every=5)
    b = analyses.step_lift(cart, t_end=1.0, record_every=5)
    assert np.max(np.abs(a['theta'] - b['theta'])) < 1e-8
    assert np.max(np.abs(a['y4'] - b['y4'])) < 1e-8
    assert b['max_drift'] < 1e-8
    c = analyses.step_lift(cart, t_end=1.0, record_every=5, project=False)
    assert c['max_drift'] < 1e-8          # Baumgarte alone
    assert np.max(np.abs(a['theta'] - c['theta'])) < 1e-8


def test_statics_lu_agrees_with_virtual_work(red):
    for h, fc in ((0.4, 70.0), (0.9, 110.0), (1.4, 150.0)):
        r = analyses.statics_lu(red, h, fc)
        assert r['f0'] == pytest.approx(red.lift_force_for(h, fc), rel=1e-10)
        assert r['fc_multiplier'] == pytest.approx(fc, abs=1e-6)
        assert abs(r['residual_29']) < 1e-6
    # NOTES.md: -9514 N at 0.4 m and -8753 N at 1.4 m for 110 N
    assert analyses.statics_lu(red, 0.4, 110.0)['f0'] == pytest.approx(-9514, abs=5)
    assert analyses.statics_lu(red, 1.4, 110.0)['f0'] == pytest.approx(-8753, abs=5)


def test_step_lift_stays_below_toggle(red):
    r = analyses.step_lift(red)
    assert np.degrees(np.max(r['theta'])) < 54.5
    assert np.degrees(r['theta'][-1]) == pytest.approx(47.0, abs=0.5)


def test_five_body_sweep_model_equals_the_rig_on_the_reduced_model(red):
    # eqs. (12)-(24): body 5 driven in displacement through k0 = the frf rig's exciter
    from panto_ros.physics import frf
    amp, freq = 0.01, 7.0
    system, f5, x5 = analyses.five_body_excited(red, amp, freq)
    rig = frf.SineRig(red, amp, 50_000.0)
    x = rig.rest.copy()
    w = 2 * math.pi * freq
    dt = 1e-3

    def fr(t, xx):
        return red.rhs(t, xx, 50_000.0 * (red.head(xx)[0] - amp * math.sin(w * t)), 0.0)
    worst = 0.0
    for i in range(400):
        t = i * dt
        x = rk4_step(fr, t, x, dt)
        x5 = rk4_step(f5, t, x5, dt)
        q, qd = system.project(x5[:15], x5[15:], t + dt)
        x5 = np.concatenate([q, qd])
        worst = max(worst, abs(x5[10] - x[1]))
    assert np.max(np.abs(system.evaluate(x5[:15], None, 0.4)[0])) < 1e-10
    # the only difference is body 5's 1 g riding along horizontally with the head
    assert worst < 1e-6
    assert abs(x[1] - red.working_height) > 5e-3    # it did move
