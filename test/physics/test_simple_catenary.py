"""The simple catenary."""

import math

import numpy as np
import pytest

from panto_ros.config import load_catenary
from panto_ros.physics.catenary.simple import SimpleCatenary, fit_span_stiffness


def test_stiffest_at_supports():
    c = load_catenary('simple')
    assert c.stiffness(0.0) == pytest.approx(c.k0 * (1 + c.variation))
    assert c.stiffness(30.0) == pytest.approx(c.k0 * (1 - c.variation))
    assert c.stiffness(60.0) == pytest.approx(c.stiffness(0.0))


def test_simple_line_is_the_fe_reference_lines_static_stiffness():
    # The shipped simple line's source: the first harmonic of the FE reference line's
    # static point stiffness over its centre span under 120 N.
    fem = load_catenary('en50318_reference')
    xs = np.arange(240.0, 300.01, 2.0)
    k = [fem.static_stiffness(x, 120.0) for x in xs]
    k0, a = fit_span_stiffness(xs, k, 60.0, support=240.0)
    simple = load_catenary('simple')
    assert simple.k0 == pytest.approx(k0, rel=0.01)
    assert simple.variation == pytest.approx(a, rel=0.01)
    assert simple.span == fem.geometry().supports[1] - fem.geometry().supports[0]


def test_wave_impedance_damping():
    c = load_catenary('simple')
    assert c.damping == pytest.approx(2 * math.sqrt(20_000 * 1.35))


def test_step_is_exact_first_order_response():
    c = SimpleCatenary(span=60, n_spans=2, k0=2000, variation=0.0, damping=300.0)
    c.reset(0.0, 0.0)
    for _ in range(200):
        c.step(1e-3, 0.0, 100.0)
    u, v = c.wire()
    tau = 300.0 / 2000.0
    assert u == pytest.approx(0.05 * (1 - math.exp(-0.2 / tau)), rel=1e-12)
    assert v == pytest.approx(0.05 / tau * math.exp(-0.2 / tau), rel=1e-9)


def test_presag_and_geometry():
    c = SimpleCatenary(span=60, n_spans=3, k0=2000, variation=0.2, damping=300.0,
                       presag=0.06, dropper_spacing=6.5, dropper_offset=4.0)
    assert c.unloaded_height(30.0) == pytest.approx(-0.06)
    assert c.unloaded_height(0.0) == 0.0
    g = c.geometry()
    assert g.supports == [0.0, 60.0, 120.0, 180.0]
    assert g.droppers[0] == pytest.approx(4.0) and all(0 < d % 60 for d in g.droppers)


def test_irregularity_rms_and_determinism():
    kw = dict(span=60, n_spans=10, k0=3000, variation=0.0, damping=300.0)
    irr = {'spectrum': 'flat', 'rms': 1e-3, 'min_wavelength': 0.5, 'max_wavelength': 20.0,
           'components': 64, 'seed': 4}
    a = SimpleCatenary(irregularity=irr, **kw)
    b = SimpleCatenary(irregularity=irr, **kw)
    x = np.linspace(0, 600, 60_001)
    za = np.array([a.unloaded_height(xi) for xi in x])
    zb = np.array([b.unloaded_height(xi) for xi in x])
    assert np.array_equal(za, zb)  # exact: the same seed and code, in this process
    assert np.sqrt(np.mean(za ** 2)) == pytest.approx(1e-3, rel=0.15)


def test_bad_values_rejected():
    with pytest.raises(ValueError, match='k0'):
        SimpleCatenary(span=60, n_spans=1, k0=-1, variation=0.1, damping=1.0)
    with pytest.raises(ValueError, match='positive'):
        SimpleCatenary(span=60, n_spans=1, k0=1, variation=1.2, damping=1.0)
