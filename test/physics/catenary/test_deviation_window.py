"""Geometry deviation on the moving window: the track's deviation, window by window."""

import numpy as np
import pytest
import yaml

from panto_ros.config import load_catenary, load_deviation, load_pantograph, load_raw
from panto_ros.physics.params import ConfigError
from panto_ros.physics.simulation import simulate

V = 300 / 3.6
# The endless line on a short window (10 spans: 2 behind, 3 ahead, a layer of one fine
# and one coarse span at each open end), so that a short run shifts it a few times.
ENDLESS = {'line.repeat': True, 'window.absorber_spans': 1, 'window.tail_spans': 1}
# A finite line of 12 spans and the moving window over it (8 spans, no tail): the
# window of test_sections.test_fe_window_over_sections_is_the_fixed_line_of_sections.
FINITE = {'spans.number': 12, 'evaluation_spans': [1, 11]}
WINDOW = dict(FINITE, **{'window.moving': True, 'window.absorber_spans': 1,
                         'window.tail_spans': 0})
SHORT = {'spans.number': 3, 'evaluation_spans': [1, 2]}


@pytest.fixture(scope='module')
def panto():
    return load_pantograph('en50318_reference')


def _file(tmp_path, name: str, **changes) -> str:
    """Write the shipped psd_5mm with ``changes`` ('a.b': value, None drops a key)."""
    spec = load_raw('deviations', 'psd_5mm')
    for key, value in changes.items():
        *head, last = key.split('.')
        d = spec
        for h in head:
            d = d[h]
        if value is None:
            d.pop(last)
        else:
            d[last] = value
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(spec))
    return str(path)


def _no_positions(tmp_path) -> str:
    """Heights and dropper lengths only: each window shares the ideal one's factors."""
    return _file(tmp_path, 'nopos', **{'droppers.position_error': None})


def _run(panto, cat, x0=300.0, distance=200.0):
    return simulate(panto, cat, speed=V, x0=x0, distance=distance)


@pytest.mark.parametrize('position_error', [0.0, 1e-12])
def test_zero_amplitude_equals_the_ideal_window(tmp_path, panto, position_error):
    # 1e-12 m of dropper-position error takes the path of a mesh of its own per window
    # (built and factorised at each shift); 0 the copies that share the ideal one's.
    zero = _file(tmp_path, 'zero', **{'vertical.psd.rms': 0.0, 'droppers.length_error': 0.0,
                                      'droppers.position_error': position_error})
    ideal = load_catenary('en50318_reference', ENDLESS)
    built = load_catenary('en50318_reference', ENDLESS, deviation=zero, seed=4)
    a, b = _run(panto, ideal), _run(panto, built)
    assert built.W == 10 and built.shifts == ideal.shifts >= 3
    assert built.model.deviation is not None and built.model.track_offset > 0
    assert np.abs(a.force - b.force).max() < 1e-9
    assert np.abs(a.wire_z - b.wire_z).max() < 1e-9


def test_one_seed_gives_the_same_run_twice_and_seeds_differ(panto):
    runs = [_run(panto, load_catenary('en50318_reference', ENDLESS, deviation='psd_5mm',
                                      seed=s)) for s in (7, 7, 8)]
    assert np.array_equal(runs[0].force, runs[1].force)
    assert np.array_equal(runs[0].wire_z, runs[1].wire_z)
    assert np.abs(runs[0].force - runs[2].force).max() > 1.0   # N


@pytest.mark.parametrize('kind', ['psd_5mm', 'no_positions'])
def test_the_window_over_the_whole_short_line_is_the_finite_line_as_built(tmp_path, panto,
                                                                         kind):
    # A window over all 3 spans is the finite line's FE model as built, to the bit: the
    # same draws (track order) and heights, the same code.
    dev = 'psd_5mm' if kind == 'psd_5mm' else _no_positions(tmp_path)
    fixed = load_catenary('en50318_reference', SHORT, deviation=dev, seed=3)
    moving = load_catenary('en50318_reference', dict(SHORT, **{'window.moving': True}),
                           deviation=dev, seed=3)
    assert moving.W == 3
    a = simulate(panto, fixed, speed=80.0, distance=150.0)
    b = simulate(panto, moving, speed=80.0, distance=150.0)
    assert np.array_equal(a.force, b.force)


@pytest.mark.parametrize('kind', ['psd_5mm', 'no_positions'])
def test_the_moving_window_is_the_finite_line_as_built(tmp_path, panto, kind):
    # The 8-span window moves along the 12-span line (4 shifts, from 240 m); the
    # tolerance is test_sections' for the ideal window moving along a finite line,
    # 0.5 % of the force's standard deviation s. Measured (2026-12-25, seed 3):
    # 4e-5 s while the window holds the rear anchor (the static shape differs at the
    # window's open front end, where the deviated wire's slope is cut), 0.23 % of s
    # once it moves (the ideal window: 4e-12 s and 0.29 % of s); the deviation itself
    # moves the force by 1.5-1.7 s.
    dev = 'psd_5mm' if kind == 'psd_5mm' else _no_positions(tmp_path)
    ideal = simulate(panto, load_catenary('en50318_reference', FINITE), speed=V, x0=0.0,
                     distance=650.0)
    fixed = simulate(panto, load_catenary('en50318_reference', FINITE, deviation=dev, seed=3),
                     speed=V, x0=0.0, distance=650.0)
    cat = load_catenary('en50318_reference', WINDOW, deviation=dev, seed=3)
    win = simulate(panto, cat, speed=V, x0=0.0, distance=650.0)
    assert cat.W == 8 and cat.shifts == 4
    sel = fixed.position >= 60.0
    s = fixed.force[sel].std(ddof=1)
    tol = 0.005 * s
    assert np.abs(win.force[sel] - fixed.force[sel]).max() < tol
    assert np.abs(win.wire_z[sel] - fixed.wire_z[sel]).max() < 1e-4          # m
    assert win.force[sel].std(ddof=1) == pytest.approx(s, rel=1e-3)
    # The deviation's own effect is far above that tolerance, where the window moves.
    moved = fixed.position >= 300.0
    assert np.abs(fixed.force[moved] - ideal.force[moved]).max() > 100 * tol


def test_a_windows_droppers_do_not_depend_on_where_the_run_started(panto):
    # Run A starts at 300 m and shifts its window along; line B is first put far ahead
    # (drawing the errors of droppers past A's), then at A's last window directly.
    a = load_catenary('en50318_reference', ENDLESS, deviation='psd_5mm', seed=5)
    _run(panto, a)
    k0 = a.k0
    assert a.shifts >= 3
    b = load_catenary('en50318_reference', ENDLESS, deviation='psd_5mm', seed=5)
    b.reset(3000.0, 0.0)
    b.reset(a.pos[0], 0.0)
    assert b.k0 == k0 and b.model is not a.model
    ma, mb = a.model, b.model
    assert ma.track_offset == mb.track_offset == a.span_start(k0)
    for name in ('dropper_x', 'z0', 'T0', 'dropper_length'):
        assert np.array_equal(getattr(ma, name), getattr(mb, name)), name
    # They are the finite line's: its i-th dropper from the start is the track's i-th.
    fixed = load_catenary('en50318_reference', {'spans.number': 16}, deviation='psd_5mm',
                          seed=5)
    first = 9 * k0
    n = ma.n_droppers
    assert first + n <= fixed.n_droppers
    assert np.allclose(ma.dropper_x + ma.track_offset, fixed.dropper_x[first:first + n],
                       rtol=0, atol=1e-9)
    design = (np.arange(k0, k0 + a.W)[:, None] * 60.0
              + load_raw('catenaries', 'en50318_reference')['parameters']['droppers']
              ['positions']).ravel()
    assert np.abs(ma.dropper_x + ma.track_offset - design).max() > 0.05   # m: moved
    dev = load_deviation('psd_5mm', 5)
    errors = dev.dropper_length_errors(fixed.n_droppers)[first:first + n]
    assert np.array_equal(ma.deviation.dropper_length_errors(n), errors)


def test_measured_heights_on_the_moving_window(tmp_path, panto):
    # The endless line runs past any survey: refused, naming the file and the line.
    path = tmp_path / 'survey.yaml'
    path.write_text(yaml.safe_dump({'source': 'test', 'vertical': {'heights': {
        'x': [0.0, 90.0, 180.0], 'dz': [0.0, 0.012, -0.006]}}}))
    with pytest.raises(ConfigError) as err:
        load_catenary('en50318_reference', ENDLESS, deviation=path)
    text = str(err.value)
    assert 'cover 0-180 m' in text and 'line.repeat' in text and str(path) in text
    assert 'en50318_reference' in text
    # A finite line's window takes a survey that covers the line, and names one that
    # does not.
    moving = dict(SHORT, **{'window.moving': True})
    cat = load_catenary('en50318_reference', moving, deviation=path)
    fixed = load_catenary('en50318_reference', SHORT, deviation=path)
    assert np.array_equal(cat.model.z0, fixed.z0)
    short = tmp_path / 'short.yaml'
    short.write_text(yaml.safe_dump({'source': 'test', 'vertical': {'heights': {
        'x': [0.0, 100.0], 'dz': [0.0, 0.0]}}}))
    with pytest.raises(ConfigError, match='cover 0-100 m'):
        load_catenary('en50318_reference', moving, deviation=short)


def test_the_windows_kept_are_bounded(panto):
    # Each start span is a window of its own: the last few are kept built, the ideal
    # window of each layout keeps the factors.
    cat = load_catenary('en50318_reference', ENDLESS, deviation='psd_5mm', seed=3)
    _run(panto, cat, distance=400.0)
    assert cat.shifts >= 6 and cat.refactors_at_shifts
    assert len(cat._built) <= 4 and len(cat._carry) <= 8
    assert sum(1 for m in cat._built.values() if m._factors) <= 4
