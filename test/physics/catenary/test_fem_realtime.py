"""Real-time modal-window catenary: modes, window moves, agreement with the full model."""

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.params import ConfigError
from panto_ros.physics.simulation import simulate

SMALL = {'spans.number': 5, 'evaluation_spans': [2, 3], 'window.spans': 3,
         'window.behind': 1, 'window.modes_up_to': 40.0, 'mesh.element_length': 0.5}


@pytest.fixture(scope='module')
def small():
    return load_catenary('en50318_modal_window', SMALL)


def test_keeps_every_mode_to_the_band(small):
    assert small.n_band > 100
    assert small.freq[small.n_band - 1] <= 40.0 < small.freq[small.n_band]
    # Attachment modes add one shape per dropper of the window.
    assert small.n_modes == small.n_band + 27


def test_window_moves_forward_and_keeps_the_overlap(small):
    small.reset(10.0, 0.0)
    rng = np.random.default_rng(1)
    small.q = rng.normal(size=small.n_modes) * 1e-3 / np.maximum(small.freq, 1.0)
    u_old = small.Phi @ small.q
    small._shift(1)
    u_new = small.Phi @ small.q
    shift = small.dofs_per_span
    # Smooth content of the second and third span carries over, the new span is at rest.
    inner = slice(shift + 40, 2 * shift - 40)
    a, b = u_new[inner.start - shift:inner.stop - shift], u_old[inner]
    assert np.abs(a - b).max() < 0.05 * np.abs(b).max()
    assert np.abs(u_new[2 * shift + 40:]).max() < 0.05 * np.abs(b).max()


def test_agrees_with_the_full_model_on_a_short_line(small):
    panto = load_pantograph('en50318_reference')
    fe = load_catenary('en50318_reference', {'spans.number': 5, 'evaluation_spans': [2, 3]})
    out = []
    for cat in (fe, small):
        r = simulate(panto, cat, speed=300 / 3.6, distance=200.0, dt=1e-3)
        q = r.quality(filter_hz=20.0)  # the standard's band; modes to 40 Hz are kept
        out.append((q.fm, q.s))
    assert small.shifts == 2
    assert out[1][0] == pytest.approx(out[0][0], rel=0.02)
    assert out[1][1] == pytest.approx(out[0][1], rel=0.05)


def test_window_needs_a_span_behind():
    with pytest.raises(ConfigError, match='window.behind = 0'):
        load_catenary('en50318_modal_window', dict(SMALL, **{'window.behind': 0}))


def test_band_below_40_hz_is_refused():
    with pytest.raises(ConfigError, match='modes_up_to = 30 Hz is below the 40 Hz'):
        load_catenary('en50318_modal_window', dict(SMALL, **{'window.modes_up_to': 30.0}))


@pytest.mark.slow
def test_reference_case_within_5_percent_of_the_full_model():
    from panto_ros.physics import quality
    from panto_ros.validation.en50318 import simulate as full
    from panto_ros.validation.en50318 import statistics
    panto = load_pantograph('en50318_reference')
    cat = load_catenary('en50318_modal_window')
    for speed in (250, 300):
        r = simulate(panto, cat, speed=speed / 3.6, distance=420.0, dt=1e-3)
        rep = quality.compute(r.force, r.position, time=r.time, filter_hz=20.0,
                              window=cat.evaluation_window())
        ref = statistics(*full(speed))
        assert rep.fm == pytest.approx(ref['fm'], rel=0.05)
        assert rep.s == pytest.approx(ref['s'], rel=0.05)


@pytest.mark.acceptance  # 30 s of CPU: left out of CI, which stays under 15 minutes
def test_two_pantographs_on_the_modal_window_match_the_fe_pair():
    # The study en50318_pair_300 (two reference pantographs 200 m apart at 300 km/h,
    # evaluated over 420-1380 m, 20 Hz) on the endless modal window against the figures
    # of the FE moving window computed by this project (panto simulate --study
    # en50318_pair_300: leading Fm 115.45 N, s 33.26 N; trailing 115.30 N, 55.09 N).
    # The 6-span window grows to hold both contact points (8 spans).
    cat = load_catenary('en50318_modal_window', {'line.repeat': True})
    pans = [load_pantograph('en50318_reference') for _ in range(2)]
    res = simulate(None, cat, speed=300 / 3.6, pantographs=pans, spacing=200.0,
                   distance=1500.0)
    assert cat.W == 8
    reps = [r.quality(filter_hz=20.0, window=(420.0, 1380.0)) for r in res.pantographs]
    for rep, (fm, s) in zip(reps, ((115.45, 33.26), (115.30, 55.09))):
        assert rep.fm == pytest.approx(fm, rel=0.005)
        assert rep.s == pytest.approx(s, rel=0.03)
    # The trailing pantograph rides the leading one's waves: much worse than it.
    assert reps[1].s > 1.5 * reps[0].s


def test_a_window_that_cannot_grow_names_the_spans_it_needs():
    # A finite 10-span line cannot hold the 11-span window pantographs 400 m apart need.
    cat = load_catenary('en50318_modal_window')
    with pytest.raises(ValueError, match='window.spans >= 11'):
        cat.reset_multi([480.0, 80.0], [120.0, 120.0])
