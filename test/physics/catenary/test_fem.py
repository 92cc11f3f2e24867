"""Finite-element catenary: elements, static shape, droppers, bad input, coupling."""

import math

import numpy as np
import pytest
from scipy.linalg import eigh

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.catenary import beam
from panto_ros.physics.catenary.fem import FemCatenary, run_coupled
from panto_ros.physics.params import ConfigError
from panto_ros.physics.simulation import simulate, simulate_monolithic

SHORT = {'spans.number': 3, 'evaluation_spans': [1, 2]}


def test_tensioned_beam_frequencies_match_theory():
    # Pinned-pinned tensioned beam: w_n^2 = (T k^2 + EI k^4) / rho, k = n pi / L.
    L, n_el, T, ei, rho = 60.0, 120, 20000.0, 195.0, 1.35
    h = L / n_el
    nd = 2 * (n_el + 1)
    K = np.zeros((nd, nd))
    M = np.zeros((nd, nd))
    for e in range(n_el):
        s = slice(2 * e, 2 * e + 4)
        K[s, s] += beam.stiffness(h, ei, T)
        M[s, s] += beam.mass(h, rho)
    free = [i for i in range(nd) if i not in (0, nd - 2)]
    w2 = eigh(K[np.ix_(free, free)], M[np.ix_(free, free)], eigvals_only=True)[:20]
    k = np.arange(1, 21) * math.pi / L
    exact = np.sqrt((T * k ** 2 + ei * k ** 4) / rho)
    assert np.allclose(np.sqrt(w2), exact, rtol=1e-4)


def test_shape_functions_interpolate_a_cubic():
    h = 0.7
    f = lambda x: 1 + 2 * x - 3 * x ** 2 + 0.5 * x ** 3  # noqa: E731
    df = lambda x: 2 - 6 * x + 1.5 * x ** 2  # noqa: E731
    nodal = np.array([f(0), df(0), f(h), df(h)])
    for xi in (0.0, 0.3, 0.77, 1.0):
        assert np.dot(beam.shape(xi, h), nodal) == pytest.approx(f(xi * h))
        assert np.dot(beam.shape_dx(xi, h), nodal) == pytest.approx(df(xi * h))


@pytest.fixture(scope='module')
def ref():
    return load_catenary('en50318_reference')


def test_static_shape_is_level_and_balanced(ref):
    z = ref.z0[0::4]
    assert np.abs(z[ref.dropper_nodes]).max() < 1e-12
    assert np.abs(z[ref.support_nodes]).max() < 1e-12
    # Between droppers the wire sags about w a^2 / (8 T) = 3.5 mm for 6.5 m.
    sag = -z[(ref.x > 23.5) & (ref.x < 30.0)].min()
    assert sag == pytest.approx(1.35 * 9.81 * 6.5 ** 2 / (8 * 20000.0), rel=0.1)
    weight = 1.35 * 9.81 * ref.length + 1.0 * 9.81 * 9
    assert ref.T0.sum() + ref.arm_static_force.sum() == pytest.approx(weight, rel=1e-9)
    assert ref.T0.min() > 60.0
    # Messenger sag at mid-span close to (w_c + w_m) L^2 / (8 T_m) = 0.668 m.
    mid = ref.dropper_length[4]
    assert 1.2 - mid == pytest.approx((1.35 + 1.07) * 9.81 * 3600 / (8 * 16000), rel=0.03)
    geo = ref.geometry()
    assert len(geo.supports) == 11 and len(geo.droppers) == 90
    assert ref.evaluation_window() == (240.0, 360.0)


def test_droppers_slacken_under_a_large_static_push():
    cat = load_catenary('en50318_reference', SHORT)
    x0 = 90.0 + 30.0  # a dropper of the middle span
    u = cat.static_response(x0, 2000.0)
    t = cat.T0 - cat.k_dropper * (u[cat.d_c] - u[cat.d_m])
    i = int(np.argmin(np.abs(cat.dropper_x - x0)))
    assert t[i] < 0  # the linear force would push: this dropper is slack
    # Equilibrium of the real (tension-only) forces: residual K u - f - corrections.
    f = np.zeros(cat.ndof)
    _, sl, N6, _ = cat._element(x0)
    f[sl] = N6 * 2000.0
    slack = t < 0
    f[cat.d_c[slack]] += -t[slack]
    f[cat.d_m[slack]] -= -t[slack]
    from panto_ros.physics.catenary.realtime import blas_sbmv
    res = blas_sbmv(cat.Kb, u) - f
    res[cat.fixed] = 0.0
    assert np.abs(res).max() < 1e-6 * 2000.0
    # A small force leaves every dropper in tension; uplift under 100 N is a few cm.
    u = cat.static_response(x0, 100.0)
    assert np.all(cat.T0 - cat.k_dropper * (u[cat.d_c] - u[cat.d_m]) > 0)
    assert 0.01 < float(N6 @ u[sl]) < 0.1


@pytest.mark.parametrize('override, text', [
    ({'droppers.positions': [5.0, 61.0]}, 'droppers.positions[1] = 61 m is outside'),
    ({'droppers.positions': [0.0, 30.0]}, 'droppers.positions[0] = 0 m is outside'),
    ({'contact_wire.tension': -1.0}, "'tension' must be > 0, got -1.0"),
    ({'messenger.tension': 0.0}, "'tension' must be > 0, got 0.0"),
    ({'mesh.element_length': 2.0}, 'mesh.element_length = 2 m is too coarse for the 20 Hz'),
    ({'mesh.element_length': 0.75, 'mesh.band': 40.0}, 'element_length = 0.75 m is too '
                                                        'coarse for the 40 Hz'),
    ({'presag': 0.009}, 'would be in compression'),
    ({'evaluation_spans': [6, 4]}, 'first < last'),
])
def test_bad_input_names_the_value(override, text):
    with pytest.raises(ConfigError, match=None) as err:
        load_catenary('en50318_reference', override)
    assert text in str(err.value)


def test_short_line_monolithic_and_partitioned_agree():
    cat = load_catenary('en50318_reference', SHORT)
    panto = load_pantograph('en50318_reference')
    hist = simulate_monolithic(cat, panto, speed=300 / 3.6, dt=1e-3, x0=0.0, x1=150.0)
    sel = (hist['position'] >= 60.0) & (hist['position'] < 120.0)
    fm, s = hist['force'][sel].mean(), hist['force'][sel].std(ddof=1)
    assert 100.0 < fm < 130.0 and 15.0 < s < 60.0
    assert np.all(np.isfinite(hist['force']))
    for coupling in ('force', 'head'):
        c2 = load_catenary('en50318_reference', dict(SHORT, coupling=coupling))
        r = simulate(panto, c2, speed=300 / 3.6, distance=150.0, dt=1e-3)
        sel2 = (r.position >= 60.0) & (r.position < 120.0)
        assert r.force[sel2].mean() == pytest.approx(fm, rel=0.01)
        assert r.force[sel2].std(ddof=1) == pytest.approx(s, rel=0.03)


def test_mesh_and_step_convergence_on_a_short_line():
    panto = load_pantograph('en50318_reference')
    out = {}
    for h, dt in ((1.0, 1e-3), (0.5, 1e-3), (0.5, 0.5e-3)):
        cat = load_catenary('en50318_reference', dict(SHORT, **{'mesh.element_length': h}))
        hist = simulate_monolithic(cat, panto, speed=250 / 3.6, dt=dt, x0=0.0, x1=150.0)
        sel = (hist['position'] >= 60.0) & (hist['position'] < 120.0)
        out[h, dt] = hist['force'][sel].std(ddof=1)
    assert out[1.0, 1e-3] == pytest.approx(out[0.5, 1e-3], rel=0.02)
    assert out[0.5, 0.5e-3] == pytest.approx(out[0.5, 1e-3], rel=0.02)


def test_wire_velocity_is_the_rate_along_the_contact_path():
    cat = load_catenary('en50318_reference', SHORT)
    dt, v = 1e-3, 80.0
    cat.reset(70.0, 120.0)
    z_prev = cat.wire()[0]
    x = 70.0
    for _ in range(50):
        x += v * dt
        cat.step(dt, x, 120.0)
    z_a, v_a = cat.wire()
    cat.step(dt, x + v * dt, 120.0)
    z_b, v_b = cat.wire()
    assert (z_b - z_a) / dt == pytest.approx(0.5 * (v_a + v_b), abs=0.02)
    assert z_prev != z_a


def test_from_params_rejects_unknown_keys(tmp_path):
    from panto_ros.config import resolve
    text = resolve('catenaries', 'en50318_reference').read_text().replace(
        '  presag: 0.0', '  presag: 0.0\n  pre_sag: 0.0')
    path = tmp_path / 'c.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match='pre_sag'):
        load_catenary(path)


def test_constructor_rejects_unknown_coupling():
    kw = FemCatenary.read_params.__doc__  # documented keywords exist
    assert kw
    with pytest.raises(ConfigError, match="'coupling'"):
        load_catenary('en50318_reference', dict(SHORT, coupling='magic'))


@pytest.mark.parametrize('h, dt', [(0.5, 1e-3), (0.25, 1e-3), (1.0, 4e-3)])
def test_step_operators_match_the_full_band_solution(h, dt):
    # The fast step's pieces against their plain band definitions: the CSR product
    # with M, and the contact responses solved on a window only (cut where they are
    # below 1e-30 of their peak) against full solves of the whole line.
    from scipy.linalg import blas, lapack

    from panto_ros.physics.catenary.fem import _lower_to_upper
    cat = load_catenary('en50318_reference', dict(SHORT, **{'mesh.element_length': h}))
    y = np.random.default_rng(1).standard_normal(cat.ndof)
    ref = blas.dsbmv(5, 1.0, cat.Mb, y, lower=1)
    assert np.abs(cat._mass_product(y) - ref).max() <= 1e-12 * np.abs(ref).max()
    fac = cat.factor(dt)
    assert fac.reach < cat.ndof // 2
    a0, a1 = 4.0 / dt ** 2, 2.0 / dt
    ab = (1.0 + a1 * cat.beta) * cat.Kb + (a0 + a1 * cat.alpha) * cat.Mb
    ab[0, cat.fixed] = 1.0
    chol = lapack.dpbtrf(_lower_to_upper(ab), lower=0)[0]
    for e in (0, 7, cat.nn // 2, cat.nn - 2):
        lo, hi, blk, gd_e, b4 = fac.element_block(cat, e)
        for j, k in enumerate((4 * e, 4 * e + 1, 4 * e + 4, 4 * e + 5)):
            unit = np.zeros(cat.ndof)
            if k not in cat.fixed_set:
                unit[k] = 1.0
            full = lapack.dpbtrs(chol, unit, lower=0)[0]
            win = np.zeros(cat.ndof)
            win[lo:hi] = blk[j]
            assert np.abs(win - full).max() <= 1e-14 * max(np.abs(full).max(), 1e-300)


def test_run_coupled_name_is_the_monolithic_simulation():
    # fem.run_coupled stays as the name the EN 50318 validation calls.
    panto = load_pantograph('en50318_reference')
    a = run_coupled(load_catenary('en50318_reference', SHORT), panto, speed=80.0, dt=1e-3,
                    x0=0.0, x1=60.0)
    b = simulate_monolithic(load_catenary('en50318_reference', SHORT), panto, speed=80.0,
                            dt=1e-3, x0=0.0, x1=60.0)
    # exact: one function under two names, run twice in this process
    assert np.array_equal(a['force'], b['force']) and np.array_equal(a['uplift'], b['uplift'])
