"""Tests of the 160EC two-coordinate model (003 eq. 4 and Kane's eq. 10)."""

import math

import numpy as np
import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.pantograph import build
from panto_ros.physics.pantograph.lagrange import DriveTorque, LagrangePantograph
from panto_ros.physics.params import ConfigError, ParamReader


@pytest.fixture(scope='module')
def panto():
    return load_pantograph('ec160_lagrange')


def _params(**over):
    base = dict(frame_equivalent_mass=37.12, head_mass=19.87, frame_stiffness=50.0,
                head_stiffness=16000.0, frame_damping=4.31, head_damping=56.4,
                static_force=110.0, upper_arm_mass_fraction=0.5,
                drive_angles=[0.0, 1.6], drive_torques=[1200.0, 250.0])
    base.update(over)
    return base


def test_registry_builds_lagrange():
    p = build('lagrange', ParamReader(_params(), 'test'), 'x')
    assert isinstance(p, LagrangePantograph)
    assert p.n_state == 4
    assert p.dof_names == ('lower_arm_angle', 'head_suspension')


def test_unknown_key_and_bad_values_rejected():
    with pytest.raises(ConfigError, match='unknown'):
        build('lagrange', ParamReader(_params(extra=1), 'test'))
    with pytest.raises(ConfigError, match='head_mass'):
        build('lagrange', ParamReader(_params(head_mass=-1.0), 'test'))
    with pytest.raises(ConfigError, match='form'):
        build('lagrange', ParamReader(_params(form='newton'), 'test'))


def test_derived_geometry(panto):
    # Working angle: where T/cos(alpha) is stationary for the linear drive.
    a = panto.alpha0
    dt = (250.0 - 1200.0) / 1.6
    assert abs(dt * math.cos(a) + panto.drive(a) * math.sin(a)) < 1e-9
    assert a == pytest.approx(0.61984, abs=1e-5)
    # Frame equivalent mass at the head equals 004's ma at alpha0.
    ja, ky, *_ = panto.coefficients(a)
    hp = 2 * panto.L * math.cos(a)
    assert (ja - panto.M6 * hp ** 2) / hp ** 2 == pytest.approx(37.12, rel=1e-12)
    assert ky == pytest.approx(panto.M6 * hp, rel=1e-12)


def test_velocity_coefficients_are_derivatives(panto):
    # ha = Ja'/2 and hy = ky' (the T of eq. 4 gives exactly these).
    eps = 1e-6
    for a in (0.2, 0.62, 1.1):
        jp, kp, *_ = panto.coefficients(a + eps)
        jm, km, *_ = panto.coefficients(a - eps)
        _, _, ha, hy, _ = panto.coefficients(a)
        assert ha == pytest.approx((jp - jm) / (4 * eps), rel=1e-6)
        assert hy == pytest.approx((kp - km) / (2 * eps), rel=1e-6)


def test_mass_matrix_positive_and_configuration_dependent(panto):
    dets = []
    for a in np.linspace(0.05, 1.4, 12):
        ja, ky, *_ = panto.coefficients(a)
        m = np.array([[ja, ky], [ky, panto.M6]])
        assert np.all(np.linalg.eigvalsh(m) > 0)
        dets.append(ja)
    assert max(dets) / min(dets) > 1.5  # Ja changes with the angle


def test_lagrange_equals_kane_pointwise(panto):
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = np.array([rng.uniform(0.05, 1.4), rng.uniform(-0.03, 0.03),
                      rng.uniform(-3, 3), rng.uniform(-2, 2)])
        fc, fa = rng.uniform(0, 300), rng.uniform(-50, 50)
        a = panto.rhs_lagrange(0.0, x, fc, fa)
        b = panto.rhs_kane(0.0, x, fc, fa)
        assert np.allclose(a, b, rtol=1e-10, atol=1e-10)


def _energy(p, x, fc):
    alpha, y, da, dy = x
    ja, ky, *_ = p.coefficients(alpha)
    kin = 0.5 * ja * da * da + ky * da * dy + 0.5 * p.M6 * dy * dy
    h = 2 * p.L * math.sin(alpha)
    v_grav = p.g * p.L * math.sin(alpha) * (p.m1 / 2 + 1.5 * p.m2) + p.M6 * p.g * (h + y)
    # -int T dalpha for the linear drive 1200 - 593.75 alpha
    s = (250.0 - 1200.0) / 1.6
    v_drive = -(1200.0 * alpha + 0.5 * s * alpha * alpha)
    v_spring = 0.5 * p.ka * (h - p.h_spring) ** 2 + 0.5 * p.ks * y * y
    return kin + v_grav + v_drive + v_spring + fc * (h + y)


@pytest.mark.parametrize('form', ['lagrange', 'kane'])
def test_energy_conserved_without_damping(form):
    # The equations alone: this swing (to 2.7 rad, over the toggle) would hit the stroke
    # ends, whose damping dissipates by design, so they are moved out of its way.
    p = load_pantograph('ec160_lagrange',
                        {'frame_damping': 0.0, 'head_damping': 0.0, 'form': form,
                         'stroke_end.lower': -10.0, 'stroke_end.upper': 10.0})
    x = np.array([0.5, p.y0 + 0.004, 0.8, -0.2])
    fc = 80.0
    e0 = _energy(p, x, fc)
    dt = 2e-4
    for _ in range(5000):
        k1 = p.rhs(0, x, fc, 0)
        k2 = p.rhs(0, x + dt / 2 * k1, fc, 0)
        k3 = p.rhs(0, x + dt / 2 * k2, fc, 0)
        k4 = p.rhs(0, x + dt * k3, fc, 0)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    kin0 = 0.5 * 100  # order of the kinetic energy involved (J)
    assert abs(_energy(p, x, fc) - e0) < 1e-6 * kin0


def test_damping_dissipates(panto):
    x = np.array([0.5, panto.y0, 0.8, -0.2])
    # Power of the damping forces is negative: compare with and without damping.
    undamped = load_pantograph('ec160_lagrange', {'frame_damping': 0.0, 'head_damping': 0.0})
    e_d = panto.efforts(x, 80.0, 0.0) - undamped.efforts(x, 80.0, 0.0)
    assert float(e_d @ x[2:]) < 0


def test_static_state_is_equilibrium(panto):
    k = 50_000.0
    for zw in (-0.3, 0.0, 0.2):
        x = panto.static_state(zw, k)
        z, v = panto.head(x)
        fc = k * (z - zw)
        assert fc > 0
        assert np.max(np.abs(panto.rhs(0.0, x, fc, 0.0))) < 1e-8
        assert v == 0.0
    x = panto.static_state(0.0, k)
    z, _ = panto.head(x)
    assert k * z == pytest.approx(panto.F0, rel=1e-3)  # F0 at the working height


def test_linearisation_is_004_two_mass_model(panto):
    m, c, k = panto.linearise()
    assert panto.linear_mck() is None  # nonlinear: never stepped as a linear model
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
    assert w2[0] == pytest.approx(0.877, rel=1e-3)
    assert w2[1] == pytest.approx(1236.74, rel=1e-4)
    assert np.allclose(m, m.T) and np.allclose(k, k.T, atol=1e-6)


def test_drive_torque_table():
    d = DriveTorque([0.0, 1.6], [1200.0, 250.0])
    assert d(0.0) == 1200.0 and d(1.6) == pytest.approx(250.0)
    assert d(0.8) == pytest.approx(725.0)
    assert d.slope(0.3) == pytest.approx(-593.75)
    with pytest.raises(ValueError):
        DriveTorque([0.0, 0.0], [1.0, 2.0])


def test_actuator_force_lifts(panto):
    x = panto.working_state()
    base = panto.rhs(0.0, x, panto.F0, 0.0)
    up = panto.rhs(0.0, x, panto.F0, 10.0)
    assert up[2] > base[2]


def test_runs_in_the_integrator(panto):
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.integrate import LinearStepper, make_stepper
    contact = PenaltyContact()
    stepper = make_stepper(panto, contact, 1e-3, 4)
    assert not isinstance(stepper, LinearStepper)
    x = panto.static_state(0.0, contact.stiffness)
    for i in range(200):
        x = stepper.step(i * 1e-3, x, 0.0, 0.0)
    z, _ = panto.head(x)
    assert contact.stiffness * z == pytest.approx(panto.F0, rel=1e-3)


def test_torque_split_sums_to_qa(panto):
    for a in (0.3, 0.62, 1.0):
        parts = panto.torques(a, 95.0, 7.0)
        qa, _ = panto.generalised_forces(0.0, a, 0.0, 95.0, 7.0)
        assert sum(parts.values()) == pytest.approx(qa, rel=1e-12)
        assert parts['drive'] == pytest.approx(1200.0 - 593.75 * a)
        assert parts['gravity'] < 0 and parts['contact'] < 0
