"""The Cartesian multibody metro pantograph (paper 000)."""

import math

import numpy as np
import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.pantograph import linkage
from panto_ros.physics.params import ConfigError


@pytest.fixture(scope='module')
def red():
    return load_pantograph('metro_multibody')


@pytest.fixture(scope='module')
def cart():
    return load_pantograph('metro_multibody', {'formulation': 'cartesian'})


def test_assembly_at_phi0_matches_notes(red):
    # NOTES.md: upper frame about -1.7 deg, push rod about -4.2 deg, head (295, 174) mm
    s = red.fk.solve(0.0)
    assert math.degrees(s['phi3']) == pytest.approx(-1.7, abs=0.05)
    assert math.degrees(s['phi2']) == pytest.approx(-4.2, abs=0.05)
    assert s['g'][0] * 1e3 == pytest.approx(295, abs=0.5)
    assert (s['g'][1] + red.geo.d3) * 1e3 == pytest.approx(174, abs=0.5)


@pytest.mark.parametrize('deg', [0.0, 5.0, 20.0, 40.0, 53.0])
def test_closed_form_satisfies_cartesian_constraints(red, deg):
    ks = linkage.kinematic_system(red.geo, 0.0)
    q = linkage.assembled_guess(red.geo, 4, math.radians(deg))
    # the driving row holds phi1 = phi0 at t = 0; compare the other 11 rows
    phi = ks.evaluate(q)[0][:-1]
    assert np.max(np.abs(phi)) < 1e-12


@pytest.mark.parametrize('deg', [2.0, 22.0, 45.0])
def test_closed_form_derivatives_match_finite_differences(red, deg):
    th, h = math.radians(deg), 1e-6
    s, sp, sm = red.fk.solve(th), red.fk.solve(th + h), red.fk.solve(th - h)
    for key in ('r1', 'r2', 'r3', 'g'):
        num = (np.array(sp[key]) - np.array(sm[key])) / (2 * h)
        assert np.allclose(num, s['d' + key], atol=1e-7)
        num2 = (np.array(sp['d' + key]) - np.array(sm['d' + key])) / (2 * h)
        assert np.allclose(num2, s['dd' + key], atol=1e-6)


def test_reduced_and_cartesian_accelerations_agree(red, cart):
    rng = np.random.default_rng(1)
    for _ in range(5):
        xr = np.array([rng.uniform(0.02, 0.8), rng.uniform(0.5, 2.0),
                       rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        fc, fa = rng.uniform(0, 200), rng.uniform(-500, 500)
        a = red.rhs(0.0, xr, fc, fa)
        xc = cart.cartesian_of(xr)
        assert cart.constraint_error(xc) < 1e-13
        b = cart.rhs(0.0, xc, fc, fa)
        assert b[14] == pytest.approx(-a[2], rel=1e-9, abs=1e-9)
        assert b[22] == pytest.approx(a[3], rel=1e-9, abs=1e-9)


def test_projection_restores_constraints(cart):
    x = cart.static_state(0.0, 50_000.0)
    bad = x + 1e-4 * np.random.default_rng(2).standard_normal(24)
    assert cart.constraint_error(bad) > 1e-6
    good = cart.project(bad)
    assert cart.constraint_error(good) < 1e-12
    _, jac, nu, _ = cart.system.evaluate(good[:12])
    assert np.max(np.abs(jac @ good[12:] - nu)) < 1e-12


def test_static_state_presses_the_wire_with_the_static_force(red, cart):
    for model in (red, cart):
        x = model.static_state(0.0, 50_000.0)
        z, v = model.head(x)
        assert 50_000.0 * z == pytest.approx(110.0, abs=0.5)
        assert v == 0.0
        d = model.rhs(0.0, x, 50_000.0 * z, 0.0)
        assert np.max(np.abs(d)) < 1e-7
    # a wire 0.2 m higher: the same lift force presses a little differently, still > 0
    z, _ = red.head(red.static_state(0.2, 50_000.0))
    assert 50_000.0 * (z - 0.2) > 0


def test_joint_state_names_every_coordinate(red, cart):
    x = red.static_state(0.0, 50_000.0)
    xc = cart.static_state(0.0, 50_000.0)
    assert len(red.dof_names) == 13 == len(set(red.dof_names))
    assert np.allclose(red.positions(x), cart.positions(xc), atol=1e-12)
    assert red.positions(x)[0] == pytest.approx(red.theta_work, abs=0.01)
    assert np.allclose(red.velocities(x), 0.0)
    assert red.n_state == 4 and cart.n_state == 24


def test_linear_mck_with_exciter_matches_notes(red):
    assert red.linear_mck() is None     # nonlinear: keeps the exact linear stepper away
    m, c, k = red.linearise()
    assert np.allclose(k, k.T, rtol=1e-5)
    # the constant-force drive makes the free pantograph statically unstable (one
    # negative stiffness eigenvalue): required |f0| falls with height
    assert np.linalg.det(k) < 0
    kk = k.copy()
    kk[1, 1] += 50_000.0
    f = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(m, kk)).real)) / (2 * math.pi)
    # NOTES.md independent rebuild: about 6.8 and 14.0 Hz
    assert f == pytest.approx([6.8, 14.0], abs=0.1)


def test_end_stops_push_back_only(red):
    lo, hi = red.theta_lo, red.theta_hi
    assert red.stop_moment(lo - 0.01, 0.0) > 0
    assert red.stop_moment(hi + 0.01, 0.0) < 0
    assert red.stop_moment(0.5 * (lo + hi), 0.0) == 0.0
    assert red.stop_moment(hi + 1e-4, 10.0) <= 0.0   # leaving fast: no pull, no push
    assert red.stop_moment(hi + 1e-4, -10.0) == 0.0


def test_config_errors():
    with pytest.raises(ConfigError, match='unknown'):
        _load_with_extra({'bogus': 1})
    with pytest.raises(ConfigError, match='exactly one'):
        _load_with_extra({'lift_force': -8000.0})


def _load_with_extra(extra):
    from panto_ros.config import load_raw
    from panto_ros.physics import pantograph
    from panto_ros.physics.params import ParamReader
    raw = load_raw('pantographs', 'metro_multibody')
    params = dict(raw['parameters'])
    params.update(extra)
    return pantograph.build('multibody', ParamReader(params, 'test'), 'test')


@pytest.mark.parametrize('deg', [0.5, 12.0, 30.0, 50.0])
def test_fused_terms_equal_the_general_kinematics(red, deg):
    th = math.radians(deg)
    s = red.fk.solve(th)
    mf, dmf = red.frame_mass(s)
    got = red.terms(th)
    want = (mf, dmf, red.gravity_moment(s), s['g'][1] + red.geo.d3, s['dg'][1])
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_runs_in_the_real_time_stepper(red, cart):
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.integrate import PantographStepper, make_stepper
    contact = PenaltyContact()
    for model in (red, cart):
        stepper = make_stepper(model, contact, 1e-3, 2)
        assert type(stepper) is PantographStepper     # nonlinear: never the exact stepper
        x = model.static_state(0.0, contact.stiffness)
        for n in range(200):
            x = stepper.step(n * 1e-3, x, 0.0, 0.0)
        # the static state is an equilibrium of the stepped model too
        assert model.head(x)[0] * contact.stiffness == pytest.approx(110.0, abs=0.5)
        assert model.constraint_error(x) < 1e-12
        assert model.assembly_branch(x) == 1.0


def test_fast_constraints_equal_the_general_ones(cart):
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = rng.standard_normal(12)
        qd = rng.standard_normal(12)
        phi, jac, nu, gam = cart.system.evaluate(q, qd)
        fphi, fjac, fgam = cart.fast_constraints.evaluate(q, qd)
        assert np.allclose(fphi, phi, atol=1e-14)
        assert np.allclose(fjac, jac, atol=1e-14)
        assert np.allclose(fgam, gam, atol=1e-13)
        assert not np.any(nu)


def test_stop_order_is_checked():
    with pytest.raises(ConfigError, match='upper_deg'):
        _load_with_extra({'stops': {'lower_deg': 0.0, 'upper_deg': -1.0, 'stiffness': 1e6,
                                    'damping': 0.0}})
