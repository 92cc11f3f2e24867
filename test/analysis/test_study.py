"""Parameter studies: shipped study files, the 002 monorail trends, bad input."""

import pytest

from panto_ros.analysis import sweep as sw
from panto_ros.physics.params import ConfigError


def _s_by_value(name):
    study = sw.load_study(name)
    rows = sw.run(sw.plan(study), jobs=1)
    return {r['value']: r['s'] for r in rows}, rows


def test_parse_values_and_range():
    assert sw.parse_values('1,3, 5,7') == [1.0, 3.0, 5.0, 7.0]
    assert sw.parse_range('1:7:4') == [1.0, 3.0, 5.0, 7.0]
    assert sw.parse_range('0:200:5') == [0.0, 50.0, 100.0, 150.0, 200.0]
    with pytest.raises(ConfigError):
        sw.parse_values('1,x')
    with pytest.raises(ConfigError):
        sw.parse_range('1:7')
    with pytest.raises(ConfigError):
        sw.parse_range('1:7:2.5')
    assert sw.parse_window('10:50') == (10.0, 50.0)
    assert sw.parse_window('none') is None
    with pytest.raises(ConfigError):
        sw.parse_window('50:10')


def test_shipped_studies_load():
    names = sw.available_studies()
    for name in ('monorail_head_mass', 'monorail_head_stiffness', 'monorail_head_damping',
                 'en50367_speed'):
        assert name in names
        study = sw.load_study(name)
        assert len(sw.plan(study)) == len(study.values)


def test_lighter_head_lowers_s():
    # 002_5d83e21e814b2087.txt, section 6.1: reducing the head mass lowers s. A robust
    # trend for a head-and-frame model (NOTES.md), asserted on the model as shipped.
    s, rows = _s_by_value('monorail_head_mass')
    values = sorted(s)
    assert values == [1.0, 3.0, 5.0, 7.0]
    for a, b in zip(values, values[1:]):
        assert s[a] < s[b], s
    assert all(r['offline_rate'] == 0.0 for r in rows)


def test_more_head_damping_lowers_s():
    # 002, section 6.3: more head damping lowers s (robust per NOTES.md).
    s, _ = _s_by_value('monorail_head_damping')
    values = sorted(s)
    for a, b in zip(values, values[1:]):
        assert s[a] > s[b], s


def test_head_stiffness_trend_reported(capsys):
    # 002, section 6.2 says a stiffer head spring lowers s; NOTES.md: this holds only
    # when the excitation stays below the head mode, so it is reported, not asserted.
    s, _ = _s_by_value('monorail_head_stiffness')
    with capsys.disabled():
        print('\n[report] head stiffness (N/m) -> s (N) on monorail_rail at 40 km/h: '
              + ', '.join(f'{k:g}: {v:.3f}' for k, v in sorted(s.items())))
    assert all(v > 0 for v in s.values())


def test_speed_study_checks_en50367_curve():
    study = sw.load_study('en50367_speed')
    rows = sw.run(sw.plan(study), jobs=1)
    for r in rows:
        v = r['speed_kmh']
        lo, hi = 0.00047 * v ** 2 + 60, 0.00097 * v ** 2 + 70
        assert r['fm_limit_low'] == pytest.approx(lo)
        assert r['fm_limit_high'] == pytest.approx(hi)
        inside = lo <= r['fm'] <= hi
        failed = r['failed_checks'].split()
        assert inside == ('fm_max' not in failed and 'fm_min' not in failed)


def _study(**kw):
    base = dict(pantograph='monorail', catenary='monorail_rail', parameter='pantograph.masses.1',
                values=[1.0, 3.0], speed=40.0, distance=60.0, profile='monorail')
    base.update(kw)
    return sw.Study(**base)


@pytest.mark.parametrize('kw, text', [
    (dict(parameter='pantograph.mass.1'), 'unknown parameter'),
    (dict(parameter='pantograph.masses.5'), 'no element'),
    (dict(parameter='catenary.k_zero'), 'unknown parameter'),
    (dict(parameter='wheel.masses.1'), 'expected speed'),
    (dict(values=[1.0, -3.0]), 'must be > 0'),
    (dict(parameter='catenary.variation', values=[0.5, 1.2]), 'variation'),
    (dict(parameter='speed', values=[40.0, 0.0]), 'speed must be > 0'),
    (dict(distance=1e5), 'cannot run'),
    (dict(speed=None), 'speed'),
    (dict(profile='uic'), 'profile'),
])
def test_bad_points_fail_before_any_run(monkeypatch, kw, text):
    calls = []
    monkeypatch.setattr(sw, 'run_point', lambda spec: calls.append(spec))
    with pytest.raises(ConfigError, match=text):
        specs = sw.plan(_study(**kw))
        sw.run(specs, jobs=1)
    assert calls == []


def test_integer_parameter_kept_integer():
    specs = sw.plan(_study(parameter='catenary.n_spans', values=[40, 60]))
    assert specs[0].catenary_overrides == {'n_spans': 40}
    with pytest.raises(ConfigError, match='integer'):
        sw.plan(_study(parameter='catenary.n_spans', values=[40.5]))


def test_parallel_equals_serial():
    specs = sw.plan(_study(values=[1.0, 3.0, 5.0]))
    serial = sw.run(specs, jobs=1)
    parallel = sw.run(specs, jobs=2)
    # Worker processes run the same code on one BLAS thread, as the serial run does, but
    # not in this process: equal to round-off over the 5400 steps (a few ulps a step,
    # 1e-12); 1e-9 stays far below the points' own differences (s 9 %, fm 2e-7 apart).
    for key in ('s', 'fm'):
        assert [r[key] for r in parallel] == pytest.approx([r[key] for r in serial],
                                                           rel=1e-9), key
    assert len({r['s'] for r in serial}) == 3


def test_dominant_frequency_is_the_support_harmonic_nearest_the_frame_mode():
    # 002 (section 5) finds one dominant frequency, about 4.3 Hz, at every speed. Here the
    # rail's supports every L excite harmonics of v / L, and the one nearest the mode of
    # the frame bouncing on the head spring (in series with contact and rail) dominates.
    import numpy as np

    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics.contact import DEFAULT_STIFFNESS
    panto, line = load_pantograph('monorail'), load_catenary('monorail_rail')
    kc = 1.0 / (1.0 / DEFAULT_STIFFNESS + 1.0 / line.k0)
    m, _, k = panto.linear_mck()
    k[-1, -1] += kc
    f_modes = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)) / (2 * np.pi)
    f_frame = f_modes[0]
    assert 4.0 < f_frame < 5.0
    study = sw.load_study('monorail_speed')
    for r in sw.run(sw.plan(study), jobs=1):
        f_pass = r['speed_kmh'] / 3.6 / line.span
        harmonics = f_pass * np.arange(1, 20)
        nearest = harmonics[np.argmin(np.abs(harmonics - f_frame))]
        assert r['dominant_hz'] == pytest.approx(nearest, abs=0.07), r['speed_kmh']
