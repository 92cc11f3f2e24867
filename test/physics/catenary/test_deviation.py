"""Geometry deviation: the PSD profile, measured heights, dropper errors, bad files."""

import numpy as np
import pytest
import yaml

from panto_ros.config import load_catenary, load_deviation, load_pantograph, load_raw
from panto_ros.physics.catenary.deviation import (
    Deviation,
    PowerLawPSD,
    RandomProfile,
    TableProfile,
    TablePSD,
)
from panto_ros.physics.catenary.fem import FemCatenary
from panto_ros.physics.params import ConfigError, ParamReader
from panto_ros.physics.simulation import simulate

SHORT = {'spans.number': 3, 'evaluation_spans': [1, 2]}
BAND = (1 / 300.0, 1 / 13.0)   # cycles/m: the shipped file's 13-300 m


def _file(tmp_path, body: dict, name='dev.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(dict({'source': 'test'}, **body)))
    return path


def _run(line, distance=70.0):
    panto = load_pantograph('en50318_reference')
    return simulate(panto, line, speed=300 / 3.6, distance=distance, dt=1e-3)


def test_zero_amplitude_equals_the_ideal_line(tmp_path):
    path = _file(tmp_path, {'seed': 4, 'vertical': {'psd': {
        'form': 'power_law', 'rms': 0.0, 'exponent': 2.0, 'wavelengths': [13.0, 300.0]}},
        'droppers': {'length_error': 0.0, 'position_error': 0.0}})
    ideal = load_catenary('en50318_reference', SHORT)
    zero = load_catenary('en50318_reference', SHORT, deviation=path)
    assert zero.deviation is not None and zero.nn == ideal.nn
    assert np.abs(zero.z0 - ideal.z0).max() < 1e-12
    assert np.abs(zero.T0 - ideal.T0).max() < 1e-9
    a, b = _run(ideal), _run(zero)
    assert np.abs(a.force - b.force).max() < 1e-9
    assert np.abs(a.wire_z - b.wire_z).max() < 1e-12


def test_one_seed_gives_the_same_run_twice_and_seeds_differ():
    runs = [_run(load_catenary('en50318_reference', SHORT, deviation='psd_5mm', seed=s))
            for s in (7, 7, 8)]
    assert np.array_equal(runs[0].force, runs[1].force)
    assert np.array_equal(runs[0].wire_z, runs[1].wire_z)
    assert np.abs(runs[0].force - runs[2].force).max() > 1.0   # N


def test_profile_periodogram_is_the_stated_psd():
    psd = PowerLawPSD(0.005, 2.0, *BAND)
    prof = RandomProfile(psd, seed=11, components=256)
    # One period sampled at 16 points per shortest wavelength: the DFT bins are the
    # multiples of df / 2, so each cosine falls on its own bin m_k.
    n = int(round(prof.period * 16 * BAND[1]))
    x = np.arange(n) * prof.period / n
    z = prof(x)
    power = 2.0 * np.abs(np.fft.rfft(z) / n) ** 2      # one-sided: a_k^2 / 2 at bin m_k
    assert power[prof.m] == pytest.approx(0.5 * prof.amplitude ** 2, rel=1e-8, abs=1e-16)
    assert np.delete(power, prof.m).max() < 1e-10 * power.max()
    # Each bin holds the PSD's power over it: S(f_k) df to within 1 % inside the band
    # (the edge bins hold the band's part of them only).
    inner = power[prof.m][1:-1]
    assert inner == pytest.approx(psd(prof.f[1:-1]) * prof.df, rel=0.01)
    # Its mean square over the period is the stated variance, rms^2.
    assert np.mean(z ** 2) == pytest.approx(0.005 ** 2, rel=1e-9)
    assert prof.variance() == pytest.approx(0.005 ** 2, rel=1e-12)


def test_ensemble_variance_is_the_stated_one():
    psd = PowerLawPSD(0.005, 2.0, *BAND)
    x = np.array([0.0, 123.4, 5000.0])
    z = np.array([RandomProfile(psd, seed=s, components=128)(x) for s in range(3000)])
    var = RandomProfile(psd, 0, components=128).variance()
    # 3000 draws: the estimate of a variance has a relative spread sqrt(2 / 3000) = 2.6 %.
    assert np.mean(z ** 2, axis=0) == pytest.approx(np.full(3, var), rel=0.1)
    assert abs(np.mean(z[:, 0])) < 4 * np.sqrt(var / 3000)


def test_a_tabulated_psd_reads_as_its_power_law():
    law = PowerLawPSD(0.005, 2.0, *BAND)
    f = np.geomspace(*BAND, 12)
    table = TablePSD(f, law(f))
    assert table.variance() == pytest.approx(0.005 ** 2, rel=1e-6)
    prof = RandomProfile(table, seed=2, components=64)
    assert prof.variance() == pytest.approx(0.005 ** 2, rel=1e-6)
    mid = np.sqrt(f[3] * f[4])
    assert table(mid) == pytest.approx(law(mid), rel=1e-9)   # exact for a power law
    assert table(BAND[1] * 1.01) == 0.0


def test_measured_heights_set_the_wire_at_its_held_points(tmp_path):
    csv = tmp_path / 'heights.csv'
    csv.write_text('# surveyed 2026\nx_m,dz_m\n0,0.0\n90,0.012\n180,-0.006\n')
    path = _file(tmp_path, {'vertical': {'heights': {'file': str(csv)}}})
    line = load_catenary('en50318_reference', SHORT, deviation=path)
    ideal = load_catenary('en50318_reference', SHORT)
    held = np.concatenate([line.support_nodes, line.dropper_nodes])
    want = np.interp(line.x[held], [0, 90, 180], [0.0, 0.012, -0.006])
    assert line.z0[4 * held] - ideal.z0[4 * held] == pytest.approx(want, abs=1e-12)
    inline = _file(tmp_path, {'vertical': {'heights': {'x': [0, 90, 180],
                                                       'dz': [0.0, 0.012, -0.006]}}}, 'b.yaml')
    same = load_catenary('en50318_reference', SHORT, deviation=inline)
    assert np.array_equal(same.z0, line.z0)
    short = _file(tmp_path, {'vertical': {'heights': {'x': [0, 100], 'dz': [0, 0]}}}, 'c.yaml')
    with pytest.raises(ConfigError, match='cover 0-100 m'):
        load_catenary('en50318_reference', SHORT, deviation=short)


def test_a_longer_dropper_lowers_the_wire_and_slackens():
    ideal = load_catenary('en50318_reference', SHORT)
    i = 13                                              # mid-span of span 2 (90 m)
    errors = np.zeros(ideal.n_droppers)
    errors[i] = 0.002

    class One(Deviation):
        def dropper_length_errors(self, n):
            return errors[:n]

    line = FemCatenary(**_short_kwargs(), deviation=One(length_error=0.002, seed=0))
    dz = line.z0[line.d_c] - ideal.z0[ideal.d_c]
    # The wire drops by part of the 2 mm (the messenger rises by the rest) and the
    # dropper carries less; its neighbours take the difference.
    assert -0.002 < dz[i] < -0.0003
    assert line.T0[i] < ideal.T0[i] - 1.0
    assert line.T0[i - 1] > ideal.T0[i - 1] and line.T0[i + 1] > ideal.T0[i + 1]
    # Its stretched length: the error less the stretch its lost tension gave back.
    assert line.dropper_length[i] - ideal.dropper_length[i] == pytest.approx(
        0.002 - (ideal.T0[i] - line.T0[i]) / ideal.k_dropper, rel=1e-6)


def _short_kwargs():
    raw = dict(load_raw('catenaries', 'en50318_reference')['parameters'])
    raw.pop('line'), raw.pop('window')
    raw['spans'] = {'number': 3, 'length': 60.0}
    raw['evaluation_spans'] = [1, 2]
    return FemCatenary.read_params(ParamReader(raw, 'test'))


@pytest.mark.parametrize('body, text', [
    ({'vertical': {'psd': {'form': 'power_law', 'rms': 0.005, 'exponent': 2,
                           'wavelengths': [300, 13]}}, 'seed': 1}, 'shortest, longest'),
    ({'vertical': {'psd': {'form': 'white', 'rms': 0.005}}, 'seed': 1}, "'form' must be"),
    ({'vertical': {'psd': {'form': 'power_law', 'rms': -1, 'exponent': 2,
                           'wavelengths': [13, 300]}}, 'seed': 1}, "'rms' must be >= 0"),
    ({'vertical': {'psd': {'form': 'power_law', 'rms': 0.005, 'exponent': 2,
                           'wavelengths': [13, 300]}}}, 'needs a seed'),
    ({'droppers': {'length_error': 0.002}}, 'need a seed'),
    ({'vertical': {'heights': {'x': [0, 5, 5], 'dz': [0, 0, 0]}}}, 'x must increase'),
    ({'vertical': {'heights': {'x': [0, 5], 'dz': [0, 3.0]}}}, 'dz is in metres'),
    ({'vertical': {'heights': {'x': [0, 5], 'dz': [0]}}}, 'same length'),
    ({'vertical': {'psd': {'form': 'table', 'frequency': [0.1, 0.01], 'density': [1, 1]}},
      'seed': 1}, "'frequency' must increase"),
    ({'vertical': {}, 'seed': 1}, "exactly one of 'psd'"),
    ({'droppers': {'length_eror': 0.002}, 'seed': 1}, "unknown key(s) ['length_eror']"),
])
def test_bad_deviation_files_name_the_culprit(tmp_path, body, text):
    path = _file(tmp_path, body)
    with pytest.raises(ConfigError) as err:
        load_deviation(path)
    assert text in str(err.value) and str(path) in str(err.value)


def test_a_file_without_source_or_an_unknown_name_is_refused(tmp_path):
    path = tmp_path / 'nosource.yaml'
    path.write_text('seed: 1\n')
    with pytest.raises(ConfigError, match="missing required key 'source'"):
        load_deviation(path)
    with pytest.raises(ConfigError, match="no deviation config named 'nope'"):
        load_deviation('nope')


@pytest.mark.parametrize('line, over, text', [
    ('simple', None, "the 'simple' catenary model does not take a geometry deviation"),
    ('en50318_modal_window', None, "the 'modal_window' catenary model does not take"),
    ('en50318_overlap', None, 'is not applied to a line with overlaps (line.overlap)'),
])
def test_models_without_a_deviation_refuse_it_by_name(line, over, text):
    with pytest.raises(ConfigError, match=None) as err:
        load_catenary(line, over, deviation='psd_5mm', seed=1)
    assert text in str(err.value)


def test_a_seed_without_a_deviation_is_refused():
    with pytest.raises(ConfigError, match='without a deviation file'):
        load_catenary('en50318_reference', SHORT, seed=3)


def test_table_profile_interpolates():
    t = TableProfile([0.0, 10.0], [0.0, 0.01])
    assert t([2.5]) == pytest.approx([0.0025])
