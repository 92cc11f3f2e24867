"""Identification of the pantograph on the rig: stepped sine, fit, the fitted model in the loop."""

import numpy as np
import pytest
import yaml

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics import frf
from panto_ros.physics.modes import modal_analysis
from panto_ros.physics.rig import loop
from panto_ros.physics.rig import pantograph_id as pid
from panto_ros.physics.rig.config import LoadCellModel

V = 250 / 3.6
#: The issue-22 case "head mass +15 %, head stiffness -20 %, frame damping x2".
OFF = {'masses': [15.0, 7.2 * 1.15], 'stiffness': [50.0, 4200.0 * 0.8],
       'damping': [180.0, 10.0]}


def integrator_rig():
    """Return the independent emulator's rig of issue 22 (3 ms, 55 Hz, 3 kg, 0.4 N, 300 Hz)."""
    rig = load_rig('virtual')
    return rig.with_actuator(delay=0.003, natural_hz=55.0, damping=0.6).with_values(
        segment_mass=3.0, load_cell=LoadCellModel(offset=8.0, noise_rms=0.4, cutoff_hz=300.0))


def errors_pct(fitted, true):
    return [100.0 * (f - t) / t for f, t in zip(fitted, true)]


@pytest.fixture(scope='module')
def en50318_fit():
    # The shipped virtual rig: load cell 12 N offset, 0.5 N rms noise, 500 Hz low-pass.
    rig = load_rig('virtual')
    meas = pid.run_virtual(load_pantograph('en50318_reference'), rig, pid.default_plan())
    return meas, pid.fit_lumped(meas, 2)


def synthetic(masses, stiffness, damping, noise=0.005, seed=1):
    freqs = np.geomspace(0.3, 20.0, 15)
    d = pid.segment_stiffness(masses, stiffness, damping, freqs, 50_000.0)
    rng = np.random.default_rng(seed)
    d = d * (1.0 + noise * (rng.standard_normal(d.size) + 1j * rng.standard_normal(d.size)))
    z = np.full(freqs.size, 0.001 + 0j)
    return pid.FrfMeasurement(freqs, z, -d * z, np.zeros(freqs.size), 100.0, 0.0, 2.0, 500.0)


@pytest.mark.parametrize('chain', [
    ([15.0, 7.2], [50.0, 4200.0], [90.0, 10.0]),              # en50318_reference
    ([10.0, 6.0, 7.12], [300.0, 14100.0, 9430.0], [70.0, 20.0, 15.0]),
])
def test_fit_recovers_a_chain_from_a_noisy_response(chain):
    m, k, c = chain
    fit = pid.fit_lumped(synthetic(m, k, c), len(m))
    err = errors_pct(fit.natural_hz, pid.natural_frequencies(m, k))
    assert max(abs(e) for e in err) < 1.0, (err, fit.as_dict())
    assert fit.rms_log_mag < 0.01  # about the 0.5 % noise put in
    # the static force reproduces the one measured at z0 (100 N)
    p = fit.pantograph()
    assert p.static_state(0.0, 50_000.0)[len(m) - 1] * 50_000.0 == pytest.approx(100.0,
                                                                                 rel=1e-9)


@pytest.mark.parametrize('name', ['en50318_reference', 'dsa380_three_mass'])
def test_segment_stiffness_is_panto_frfs_exact_response(name):
    # The fit's continued fraction against panto frf's matrix solve on its 50 kN/m
    # exciter spring: the force on the head per unit exciter displacement.
    p = load_pantograph(name)
    freqs = np.geomspace(0.1, 30.0, 25)
    ex = frf.exact_response(p, freqs)
    force = ex.apparent_mass * -(2 * np.pi * freqs) ** 2 * ex.transmissibility
    d = pid.segment_stiffness(p.masses, p.stiffness, p.damping, freqs, 50_000.0)
    assert np.max(np.abs(d / force - 1.0)) < 1e-9


def test_fit_of_a_nearly_free_frame_finds_the_modes_it_can_see():
    # dsa380_three_mass: undamped upper elements and a 0.1 N/m frame spring, whose
    # 0.012 Hz mode no dynamic test sees; the two others it does.
    p = load_pantograph('dsa380_three_mass')
    fit = pid.fit_lumped(synthetic(p.masses, p.stiffness, p.damping), 3)
    err = errors_pct(fit.natural_hz[1:], modal_analysis(p)[0][1:])
    assert max(abs(e) for e in err) < 1.0, (err, fit.as_dict())
    assert not fit.degenerate  # undamped elements are no degeneracy


def test_a_chain_of_the_wrong_size_shows_in_the_residual():
    m, k, c = [10.0, 6.0, 7.12], [300.0, 14100.0, 9430.0], [70.0, 20.0, 15.0]
    two = pid.fit_lumped(synthetic(m, k, c, noise=0.0), 2)
    assert two.rms_log_mag > 0.05, two.as_dict()


def test_frf_and_fit_recover_the_virtual_rigs_pantograph(en50318_fit):
    meas, fit = en50318_fit
    true = modal_analysis(load_pantograph('en50318_reference'))[0]
    err = errors_pct(fit.natural_hz, true)
    assert max(abs(e) for e in err) < 2.0, (err, fit.as_dict())
    assert meas.settled.all(), meas.dwell
    assert fit.rms_log_mag < 0.02 and fit.rms_phase_deg < 1.0, fit.as_dict()
    assert not fit.degenerate
    assert fit.static_force == pytest.approx(120.0, rel=0.01)
    # inside the envelope all along: no saturation, amplitudes within the plan's bounds
    assert meas.info['saturated_substeps'] == 0
    assert np.max(np.abs(meas.z)) <= 0.02 + 1e-4
    assert np.max(np.abs(meas.force)) < 0.3 * meas.static_force


def test_the_fitted_model_meets_the_exact_knowledge_row(en50318_fit, tmp_path):
    # issue 22's target for exact knowledge, with the bridge given the fitted model:
    # truth s within 2 % of the pure simulation, max within 5 %, reported s within 2 %
    # of the truth (simple line, 250 km/h, 5 ms / 40 Hz). The batch loop forgives small
    # model errors; a wrong one fails here (measured: head mass x0.5 trips
    # contact_chatter, head mass x2 with head stiffness /2 leaves s +12 %).
    _, fit = en50318_fit
    pan, cat = 'en50318_reference', 'simple'
    # the bridge loads its model from the written config (rig_bridge's pantograph path)
    path = tmp_path / 'fitted.yaml'
    path.write_text(yaml.safe_dump(fit.config('fitted by panto rig fit from a test')))
    model = load_pantograph(str(path))
    ref = loop.reference(load_pantograph(pan), load_catenary(cat), speed=V)
    rig = loop.fidelity_case_rig(load_rig('virtual'), 0.005, 40.0)
    run = loop.run_loop(load_pantograph(pan), load_catenary(cat), rig, speed=V,
                        predictor='model', line_copy=load_catenary(cat),
                        pantograph_model=model)
    truth = loop.summary(run.quality('true_force'))
    reported = loop.summary(run.quality())
    err = loop.errors_pct(truth, ref)
    assert run.would_trip is None, run.would_trip
    assert abs(err['s']) < 2.0 and abs(err['max']) < 5.0, err
    assert abs(reported['s'] - truth['s']) < 0.02 * truth['s'], (reported, truth)


def test_the_fit_follows_the_pantograph_on_the_rig_not_its_config():
    # The rig's pantograph is not the config's (issue 22's +15 % / -20 % / x2 case), on
    # the independent emulator's rig: the fit finds the rig's, which the config misses.
    rig = integrator_rig()
    on_rig = load_pantograph('en50318_reference', OFF)
    meas = pid.run_virtual(on_rig, rig, pid.default_plan(), seed=3)
    fit = pid.fit_lumped(meas, 2)
    true = modal_analysis(on_rig)[0]
    err = errors_pct(fit.natural_hz, true)
    assert max(abs(e) for e in err) < 2.0, (err, fit.as_dict())
    config = modal_analysis(load_pantograph('en50318_reference'))[0]
    assert abs(errors_pct(config, true)[1]) > 10.0  # the config's head mode is that far off


def test_a_wrong_actuator_model_shows_in_the_residual(rig):
    # The inertia correction runs the identified actuator model between samples: told
    # 40 Hz for a true 48 Hz, the fit's residual grows from 0.5 % to about 9 %
    # (measured; the frame's mode then +3.5 %): identify the actuator first.
    meas = pid.run_virtual(load_pantograph('en50318_reference'), rig, pid.default_plan(),
                           true_rig=rig.with_actuator(natural_hz=48.0))
    fit = pid.fit_lumped(meas, 2)
    assert fit.rms_log_mag > 0.03, fit.as_dict()


def test_plan_refuses_a_contact_point_off_the_rig(rig):
    with pytest.raises(ValueError, match='z0'):
        pid.default_plan(z0=rig.pantograph_stop + 0.01).check(rig)
    with pytest.raises(ValueError, match='z0'):
        pid.default_plan(z0=rig.limits.stroke[0] - 0.01).check(rig)


def test_the_test_stops_when_the_contact_is_lost(rig):
    # The load cell reads no contact: the envelope's contact loss after 100 ms.
    test = pid.SteppedSine(rig, pid.default_plan(z0=0.0), 1e-3, tare=0.0)
    with pytest.raises(pid.FrfAborted, match='contact force -1.0 N below 1 N'):
        for n in range(5000):
            test.command()
            test.on_sample(n * 1e-3, -1.0, 0.0, 0.0)
    assert 100 <= test.n <= 102


def test_the_test_stops_on_the_envelope(rig):
    test = pid.SteppedSine(rig, pid.default_plan(z0=0.0), 1e-3, tare=0.0)
    test.on_sample(0.0, 100.0, 0.0, 0.0)
    test.command()
    with pytest.raises(pid.FrfAborted, match='envelope: segment velocity 0.900 m/s'):
        test.on_sample(1e-3, 100.0, 0.0, 0.9)


def test_measurement_round_trips_through_its_file_form(en50318_fit):
    meas, _ = en50318_fit
    back = pid.FrfMeasurement.from_dict(meas.as_dict())
    assert np.allclose(back.apparent_mass, meas.apparent_mass, rtol=1e-12)
    assert np.array_equal(back.settled, meas.settled)
    d = meas.as_dict()
    del d['contact_force_n']
    with pytest.raises(ValueError, match='contact_force_n'):
        pid.FrfMeasurement.from_dict(d, 'm.yaml')
