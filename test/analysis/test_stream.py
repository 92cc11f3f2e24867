"""Streaming analysis core against the physics core's batch metrics."""

import numpy as np
import pytest

from panto_ros.analysis import stream
from panto_ros.analysis.analyze import ForceAnalysis, Options
from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics import quality
from panto_ros.physics.simulation import simulate


@pytest.fixture(scope='module')
def run():
    p = load_pantograph('en50318_reference')
    c = load_catenary('simple')
    return simulate(p, c, speed=250 / 3.6, distance=300.0), c


def _blocks(n, size):
    edges = list(range(0, n, size)) + [n]
    return list(zip(edges[:-1], edges[1:]))


def test_chunked_zero_phase_filter_equals_whole_array_filter():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(size=50_000)) + 100.0
    want = quality.lowpass(x, 1000.0, 20.0)
    filt = stream.ZeroPhaseLowpass(1000.0, 20.0, block=3000)
    out = []
    for a, b in _blocks(x.size, 777):
        out.append(filt.push(x[a:b], np.arange(a, b))[0])
    out.append(filt.finish()[0])
    got = np.concatenate(out)
    assert got.size == x.size
    assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(x))


@pytest.mark.parametrize('filter_hz, window', [(20.0, (60.0, 240.0)), (None, None),
                                               (20.0, None)])
def test_stream_report_equals_batch(run, filter_hz, window):
    res, _ = run
    want = quality.compute(res.force, res.position, time=res.time, filter_hz=filter_hz,
                           fs=1.0 / res.dt, window=window)
    ana = ForceAnalysis(Options(filter_hz=filter_hz, window=window, plots=True))
    v = np.full(res.time.size, res.speed)
    for a, b in _blocks(res.time.size, 1234):
        ana.add_odometry(res.time[a:b], res.position[a:b], v[a:b])
        ana.add_force(res.time[a:b], res.force[a:b])
    got = ana.finish().report
    for key in ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
                'loss_of_contact_percent', 'distance', 'duration'):
        assert getattr(got, key) == pytest.approx(getattr(want, key), rel=1e-9, abs=1e-9), key
    assert got.samples == want.samples
    assert got.loss_events == want.loss_events


def test_stream_counts_loss_of_contact_like_batch():
    t = np.arange(20_000) * 1e-3
    x = 20.0 * t
    f = 100 + 120 * np.sin(2 * np.pi * 3.0 * t)
    f[f < 0] = 0.0
    want = quality.compute(f, x, time=t, filter_hz=20.0, fs=1000.0, window=(10.0, 350.0))
    ana = ForceAnalysis(Options(filter_hz=20.0, window=(10.0, 350.0), speed_kmh=72.0))
    for a, b in _blocks(t.size, 999):
        ana.add_force(t[a:b], f[a:b])
    got = ana.finish().report
    assert want.loss_events > 10
    assert got.loss_events == want.loss_events
    assert got.offline_rate == pytest.approx(want.offline_rate, rel=1e-9)
    assert got.s == pytest.approx(want.s, rel=1e-9)


def test_welch_matches_scipy_and_finds_the_peak():
    from scipy.signal import welch
    rng = np.random.default_rng(2)
    fs = 1000.0
    t = np.arange(200_000) / fs
    y = 3 * np.sin(2 * np.pi * 4.3 * t) + rng.normal(size=t.size)
    spec = stream.WelchSpectrum(fs, segment_s=20.0)
    for a, b in _blocks(t.size, 4321):
        spec.add(y[a:b])
    f, p = spec.result()
    n = spec.nperseg
    fw, pw = welch(y, fs, window='hann', nperseg=n, noverlap=n // 2, detrend='constant')
    assert np.allclose(f, fw)
    assert np.allclose(p, pw, rtol=1e-9)
    assert stream.dominant_frequency(f, p) == pytest.approx(4.3, abs=f[1])


def test_envelope_and_histogram_bounded_and_exact_totals():
    rng = np.random.default_rng(3)
    x = np.linspace(0, 5000, 300_000)
    y = rng.normal(100, 10, x.size)
    env = stream.Envelope(width=0.01, max_bins=500)
    hist = stream.AdaptiveHistogram(max_bins=100)
    for a, b in _blocks(x.size, 10_000):
        env.add(x[a:b], y[a:b])
        hist.add(y[a:b])
    arr = env.arrays()
    assert arr['x'].size <= 500
    assert arr['min'].min() == y.min() and arr['max'].max() == y.max()
    assert np.sum(env.cnt) == x.size
    edges, counts = hist.result()
    assert counts.sum() == x.size and counts.size <= 100
    assert edges[0] <= y.min() and edges[-1] >= y.max()


def test_memory_does_not_grow_with_the_record():
    # Two records, 4x apart in length: the state kept (traced peak) stays the same size.
    import tracemalloc

    def peak(n_blocks):
        block = 2000
        ana = ForceAnalysis(Options(filter_hz=20.0, window=None, plots=True))
        if n_blocks > 1:
            tracemalloc.start()
        for i in range(n_blocks):
            t = (np.arange(block) + i * block + 1) * 1e-3
            ana.add_odometry(t, 25.0 * t, np.full(block, 25.0))
            ana.add_force(t, 100 + 20 * np.sin(2 * np.pi * 4.3 * t))
        ana.finish()
        if n_blocks == 1:
            return 0
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    peak(1)  # imports (scipy.signal...) outside the measurement
    short, long = peak(60), peak(240)  # 120k and 480k samples
    # Keeping the record (time, position, raw and filtered force) would add 360k x 32 B.
    assert long - short < 2e6, (short, long)


def test_envelope_fast_path_equals_general_path():
    rng = np.random.default_rng(4)
    x = np.sort(rng.uniform(0, 300, 50_000))
    y = rng.normal(size=x.size)
    fast, slow = stream.Envelope(0.1, 1000), stream.Envelope(0.1, 1000)
    for a, b in _blocks(x.size, 3000):
        fast.add(x[a:b], y[a:b])
        perm = rng.permutation(b - a)  # unsorted: the ufunc.at path
        slow.add(x[a:b][perm], y[a:b][perm])
    fa, sa = fast.arrays(), slow.arrays()
    # exact: bin centres and samples selected, no sums; the means add in another order
    for key in ('x', 'min', 'max'):
        np.testing.assert_array_equal(fa[key], sa[key])
    np.testing.assert_allclose(fa['mean'], sa['mean'], rtol=1e-12)
