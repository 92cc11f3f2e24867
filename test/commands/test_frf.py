"""``panto frf`` and :mod:`panto_ros.physics.frf` on a two-mass lumped pantograph."""

import json
import math

import numpy as np
import pytest

from panto_ros.commands import frf as frf_cmd
from panto_ros.physics import frf
from panto_ros.physics.pantograph.base import Pantograph


class TwoMass(Pantograph):
    """Head m1 on k1/c1 over a frame m2 on k2/c2 with a constant uplift F0.

    Written here, independently of LumpedPantograph, with the head as coordinate 0.
    """

    name = 'two_mass_test'
    dof_names = ('head', 'frame')

    def __init__(self, m1=7.2, m2=15.0, k1=9000.0, k2=160.0, c1=20.0, c2=60.0, f0=120.0):
        self.m = np.diag([m1, m2])
        self.c = np.array([[c1, -c1], [-c1, c1 + c2]])
        self.k = np.array([[k1, -k1], [-k1, k1 + k2]])
        self.f0 = f0
        self.minv = np.linalg.inv(self.m)

    @property
    def n_state(self):
        return 4

    def rhs(self, t, x, fc, fa):
        q, v = x[:2], x[2:]
        f = np.array([-fc, self.f0 + fa])
        return np.concatenate([v, self.minv @ (f - self.c @ v - self.k @ q)])

    def head(self, x):
        return float(x[0]), float(x[2])

    def static_state(self, wire_height, contact_stiffness):
        kk = self.k.copy()
        kk[0, 0] += contact_stiffness
        q = np.linalg.solve(kk, [contact_stiffness * wire_height, self.f0])
        return np.concatenate([q, [0.0, 0.0]])

    def linear_mck(self):
        return self.m, self.c, self.k


def _analytic(model, k_e, f):
    w = 2 * math.pi * f
    kk = model.k.copy()
    kk[0, 0] += k_e
    dyn = kk - w * w * model.m + 1j * w * model.c
    x = np.linalg.solve(dyn, [k_e, 0.0])      # unit exciter displacement
    return x[0]


def test_peaks_agree_with_linear_mck_eigenfrequencies():
    model = TwoMass()
    lin = frf.linear_peaks(model, 50_000.0)
    assert len(lin) == 2
    freqs = np.geomspace(0.8 * lin[0], 1.25 * lin[1], 10)
    res = frf.frequency_response(model, freqs, method='stepped-sine', amplitude=0.005,
                                 exciter_stiffness=50_000.0, settle_tol=5e-3)
    assert len(res.peaks_hz) == 2
    # the identified resonances are the undamped eigenfrequencies with the exciter
    for got, ref in zip(res.peaks_hz, lin):
        assert got == pytest.approx(ref, rel=2e-3)
    # peak picking is biased by the damping and the other mode (3.36 vs 3.60 Hz here)
    assert res.peak_max_hz[0] < 0.97 * lin[0]
    assert all(0 < z < 0.3 for z in res.peak_damping)
    assert not res.unsettled_hz


def test_transmissibility_and_receptance_match_the_linear_solution():
    model = TwoMass()
    k_e = 50_000.0
    freqs = np.array([0.5, 3.0, 9.0])
    res = frf.frequency_response(model, freqs, method='stepped-sine', amplitude=0.002,
                                 exciter_stiffness=k_e, refine=False)
    for i, f in enumerate(freqs):
        t = _analytic(model, k_e, f)
        assert res.transmissibility[i] == pytest.approx(t, rel=5e-3)
        # receptance of the pantograph alone: z / F with F = -k_e (z - z_e)
        assert res.receptance[i] == pytest.approx(t / (-k_e * (t - 1.0)), rel=5e-3)
    # at high frequency the apparent mass tends to the head mass
    hi = frf.frequency_response(model, [40.0], method='stepped-sine', amplitude=0.001,
                                exciter_stiffness=k_e, refine=False, dt_max=2e-4)
    w = 2 * math.pi * 40.0
    analytic = (model.k[0, 0] - w * w * model.m[0, 0]) / (-w * w)  # frame nearly still
    assert abs(hi.apparent_mass[0]) == pytest.approx(abs(analytic), rel=0.05)


def test_peaks_do_not_depend_on_the_model_class():
    # a model without linear_mck still gets a time-domain answer
    class NoLinear(TwoMass):
        def linear_mck(self):
            return None
    model = NoLinear()
    with pytest.raises(ValueError):
        frf.linear_peaks(model)
    res = frf.frequency_response(model, np.geomspace(2.0, 30.0, 10), amplitude=0.005,
                                 refine=False)
    assert res.method.startswith('stepped sine')  # auto: no linear_mck
    assert len(res.peaks_hz) == 2


def test_command_json(monkeypatch, capsys):
    monkeypatch.setattr(frf_cmd, 'load_pantograph', lambda name: TwoMass())
    import argparse
    parser = argparse.ArgumentParser()
    frf_cmd.add_arguments(parser)
    args = parser.parse_args(['--pantograph', 'x', '--json', '--points', '8',
                              '--fmin', '2', '--fmax', '20'])
    assert frf_cmd.run(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert isinstance(out['peaks_hz'], list) and len(out['peaks_hz']) == 2
    for got, ref in zip(out['peaks_hz'], out['linear_peaks_hz']):
        assert got == pytest.approx(ref, rel=2e-3)
    assert len(out['freq_hz']) == 8 == len(out['receptance_abs_m_per_n'])


def test_command_text_and_plot(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(frf_cmd, 'load_pantograph', lambda name: TwoMass())
    import argparse
    parser = argparse.ArgumentParser()
    frf_cmd.add_arguments(parser)
    png = tmp_path / 'frf.png'
    args = parser.parse_args(['--pantograph', 'x', '--points', '6', '--fmin', '2',
                              '--fmax', '15', '--no-refine', '--plot', str(png)])
    assert frf_cmd.run(args) == 0
    text = capsys.readouterr().out
    assert 'resonances with the head on the exciter' in text
    assert png.stat().st_size > 1000
    bad = parser.parse_args(['--pantograph', 'x', '--fmin', '5', '--fmax', '1'])
    assert frf_cmd.run(bad) == 2


def test_lumped_two_mass_from_config_agrees_with_its_modes():
    # the shipped EN 50318 two-mass model (LumpedPantograph: head is the last coordinate)
    from panto_ros.config import load_pantograph
    from panto_ros.physics.modes import modal_analysis
    model = load_pantograph('en50318_reference')
    lin = frf.linear_peaks(model, 50_000.0)
    # panto modes' eigenproblem, with the exciter spring added on the head coordinate
    m, c, k = model.linear_mck()
    e_h = frf.head_vector(model, 2)
    assert list(e_h) == [0.0, 1.0]

    class WithExciter:
        name = 'x'

        def linearise(self):
            return m, c, k + 50_000.0 * np.outer(e_h, e_h)
    freqs, _, _ = modal_analysis(WithExciter())
    assert lin == pytest.approx(list(freqs), rel=1e-10)
    res = frf.frequency_response(model, np.geomspace(1.0, 20.0, 14), method='stepped-sine',
                                 amplitude=0.005, exciter_stiffness=50_000.0)
    assert len(res.peaks_hz) == 2
    for got, ref in zip(res.peaks_hz, lin):
        assert got == pytest.approx(ref, rel=2e-3)
    # the frame mode (zeta 0.2, the head barely moves in it): peak picking misses by 18 %
    assert res.peak_max_hz[0] < 0.85 * lin[0]


def _cli(*argv):
    import argparse
    parser = argparse.ArgumentParser()
    frf_cmd.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_exact_receptance_peaks_are_the_natural_frequencies_of_ec160(capsys):
    # 004's undamped two-mass model: the stepped sine never settles on it (issue 12);
    # the exact response's receptance peaks are eq. (8)'s modes, 0.149 and 5.597 Hz
    from panto_ros.config import load_pantograph
    from panto_ros.physics.modes import modal_analysis
    model = load_pantograph('ec160_two_mass')
    modes, _, _ = modal_analysis(model)
    assert frf_cmd.run(_cli('--pantograph', 'ec160_two_mass', '--json')) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['method'].startswith('exact')
    assert out['receptance_peaks_hz'] == pytest.approx(list(modes), abs=1e-4)
    assert out['receptance_peaks_hz'] == pytest.approx([0.149, 5.597], abs=5e-4)
    # on the exciter spring: the eigenfrequencies of (M, K + k_e e_h e_h^T), undamped
    assert out['peaks_hz'] == pytest.approx(out['linear_peaks_hz'], abs=1e-4)
    assert out['peak_max_hz'] == pytest.approx(out['peaks_hz'], abs=1e-4)
    assert out['peak_damping_ratio'] == [0.0, 0.0]
    assert out['unsettled_hz'] == []


def test_exact_en50318_reference_peaks_hold():
    from panto_ros.config import load_pantograph
    res = frf.frequency_response(load_pantograph('en50318_reference'), method='exact')
    assert res.peaks_hz == pytest.approx([2.570, 13.83], rel=1e-3)
    assert res.method.startswith('exact')


def test_exact_and_stepped_sine_agree_on_a_damped_linear_model():
    model = TwoMass()
    k_e = 50_000.0
    freqs = np.geomspace(1.0, 20.0, 12)
    exact = frf.frequency_response(model, freqs, method='exact', exciter_stiffness=k_e)
    rig = frf.frequency_response(model, freqs, method='stepped-sine', amplitude=0.005,
                                 exciter_stiffness=k_e, settle_tol=5e-3)
    assert not rig.unsettled_hz
    for f, t in zip(freqs, exact.transmissibility):
        assert t == pytest.approx(_analytic(model, k_e, f), rel=1e-10)
    np.testing.assert_allclose(rig.transmissibility, exact.transmissibility, rtol=5e-3)
    np.testing.assert_allclose(rig.receptance, exact.receptance, rtol=5e-3)
    np.testing.assert_allclose(rig.apparent_mass, exact.apparent_mass, rtol=5e-3)
    assert rig.peaks_hz == pytest.approx(exact.peaks_hz, rel=2e-3)
    assert rig.peak_damping == pytest.approx(exact.peak_damping, rel=0.05)


def test_unsettled_points_are_left_out_of_the_peaks(monkeypatch):
    # a point that does not settle, made to look like a resonance halfway between the
    # modes: it must be reported and never become a peak
    model = TwoMass()
    freqs = np.geomspace(2.0, 20.0, 12)
    fake = freqs[6]
    real = frf.SineRig.measure

    def measure(self, freq, start=None):
        p = real(self, freq, start)
        if freq == fake:
            p.head *= 30.0
            p.settled = False
        return p
    monkeypatch.setattr(frf.SineRig, 'measure', measure)
    for refine in (False, True):
        res = frf.frequency_response(model, freqs, method='stepped-sine', amplitude=0.005,
                                     settle_tol=5e-3, refine=refine)
        assert res.unsettled_hz == [fake]
        assert len(res.peaks_hz) == 2
        assert all(abs(math.log(f / fake)) > 0.1 for f in res.peaks_hz + res.peak_max_hz)
        assert not res.settled[6] and res.settled.sum() == 11
    # the fit over the settled points still finds the modes
    assert res.peaks_hz == pytest.approx(frf.linear_peaks(model), rel=5e-3)


def test_command_says_which_points_did_not_settle(monkeypatch, capsys):
    # the undamped ec160 model on the rig: no point settles, so no peak may be reported
    assert frf_cmd.run(_cli('--pantograph', 'ec160_two_mass', '--method', 'stepped-sine',
                            '--points', '4', '--fmin', '2', '--fmax', '12',
                            '--max-dwell', '1')) == 0
    text = capsys.readouterr().out
    assert 'NOT SETTLED within 1 s at 4 of 4 frequencies' in text
    assert 'resonances with the head on the exciter (Hz): none found' in text
    assert 'peaks of the receptance |Z_head / F| (Hz): none found' in text
    assert sum(line.endswith(' *') for line in text.splitlines()) == 4


def test_exact_needs_a_linearisation(capsys):
    class NoLinear(TwoMass):
        def linear_mck(self):
            return None
    with pytest.raises(ValueError, match='no linearisation'):
        frf.frequency_response(NoLinear(), [1.0, 2.0], method='exact')
    with pytest.raises(ValueError, match='unknown FRF method'):
        frf.frequency_response(TwoMass(), [1.0, 2.0], method='fft')
    assert frf_cmd.run(_cli('--pantograph', 'ec160_two_mass', '--amplitude', '0')) == 2
    assert '--amplitude must be a positive number' in capsys.readouterr().err


def test_exact_on_request_linearises_a_non_linear_model():
    # 003's Lagrange model linearises at alpha0 to 004's two-mass model (its config says
    # so): the head row is the Jacobian of the head height there, not a secant
    from panto_ros.config import load_pantograph
    model = load_pantograph('ec160_lagrange')
    assert model.linear_mck() is None
    res = frf.frequency_response(model, method='exact')
    assert 'linearise()' in res.method
    assert res.receptance_peaks_hz == pytest.approx([0.149, 5.597], abs=5e-4)
    m, _, k, head, source = frf.linear_system(model)
    assert source == 'linearise'
    assert res.peaks_hz == pytest.approx(
        frf.linear_peaks(mck=(m, None, k), head=head), rel=2e-3)
