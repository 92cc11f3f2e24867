"""The bridge's frf task (BridgeCore with a SinePlan), batch: ``loop.frf_session``.

The same stepped sine as ``pantograph_id.run_virtual`` (the batch ``panto rig frf``), but
reached through the bridge's approach and run under its force estimate, envelope and
command shaper; it ends parked (measured). A stop of the sine or a trip of the envelope
ends it with the reason, parked, and no measurement.
"""

import dataclasses

import numpy as np
import pytest

from panto_ros.config import load_pantograph, load_rig
from panto_ros.physics.modes import modal_analysis
from panto_ros.physics.rig import loop
from panto_ros.physics.rig import pantograph_id as pid
from panto_ros.physics.rig.config import LoadCellModel

DT = 0.002


def quick_rig():
    """Return the shipped virtual rig without noise, with a short tare and fast ramps."""
    rig = load_rig('virtual')
    return dataclasses.replace(
        rig, load_cell=LoadCellModel(offset=12.0, noise_rms=0.0, cutoff_hz=500.0),
        park=0.11, approach_velocity=0.2, park_velocity=0.2, tare_samples=100,
        settle_time=0.2)


def short_plan(fmax=7.0):
    return pid.default_plan(0.0, 5.0, fmax, 3, max_amplitude=0.003)


def test_the_bridge_measures_what_the_batch_path_measures():
    rig = quick_rig()
    run = loop.frf_session(load_pantograph('en50318_reference'), rig, short_plan(), dt=DT)
    assert run['trip'] is None and run['parked'] and run['phase'] == 'inactive', run['trip']
    meas = run['measurement']
    assert meas.settled.all()
    batch = pid.run_virtual(load_pantograph('en50318_reference'), rig, short_plan(), dt=DT)
    ratio = meas.stiffness / batch.stiffness
    # The frame's slow mode rings on from the approach at 5 Hz (2.4e-3); above, < 2e-4.
    assert np.max(np.abs(ratio - 1.0)) < 0.01, ratio
    assert meas.static_force == pytest.approx(batch.static_force, abs=0.2)
    core = run['core']
    # The sine stays inside the shaper's slew limits (no command was shaped) and the
    # actuator follows its model.
    assert core.shaper.limited == 0
    assert core.follow.max_error < 1e-6
    assert core.offset_drift == pytest.approx(0.0, abs=0.5)


def test_a_stop_of_the_sine_trips_and_parks_without_a_measurement():
    # The jump from 7.7 to 12 Hz, by the contact spring's mode, outgrows the forecast.
    run = loop.frf_session(load_pantograph('en50318_reference'), quick_rig(),
                           short_plan(12.0), dt=DT)
    assert run['measurement'] is None
    assert run['trip']['code'] == 'frf_stopped', run['trip']
    assert 'the contact may not hold' in run['trip']['reason']
    assert run['trip']['context']['phase'] == 'frf'
    assert run['parked'] and not run['park_failed']


def test_an_envelope_trip_during_the_sine_parks_without_a_measurement():
    # The load cell gains 250 N at t = 3 s (in the sine): the force limit (350 N for
    # 50 ms) trips, whatever the stepped sine thinks of it.
    def fault(s, n):
        return dataclasses.replace(s, load_cell=s.load_cell + 250.0) if s.t >= 3.0 else s
    run = loop.frf_session(load_pantograph('en50318_reference'), quick_rig(), short_plan(),
                           dt=DT, fault=fault)
    assert run['measurement'] is None
    assert run['trip']['code'] == 'force', run['trip']
    assert run['trip']['context']['phase'] == 'frf'
    assert 3.05 <= run['trip']['t'] < 3.1
    assert run['parked']
    # ... and the load cell read again at park says it drifted by those 250 N.
    assert run['core'].offset_drift == pytest.approx(250.0, abs=1.0)


def test_the_plan_must_fit_the_rig():
    with pytest.raises(ValueError, match='z0 = 0.12 m is at or above the panhead stop'):
        loop.frf_session(load_pantograph('en50318_reference'), quick_rig(),
                         pid.default_plan(0.12, 5.0, 7.0, 3), dt=DT)


@pytest.mark.acceptance
def test_the_bridge_recovers_the_natural_frequencies_over_the_full_band():
    # The shipped virtual rig (0.5 N noise), the default band, 1 kHz: about 40 s of CPU.
    # Measured: -0.19 % and +0.26 % (the batch path: +0.68 %, +0.07 %).
    rig = load_rig('virtual')
    run = loop.frf_session(load_pantograph('en50318_reference'), rig, pid.default_plan())
    assert run['trip'] is None and run['parked']
    fit = pid.fit_lumped(run['measurement'], 2)
    truth = modal_analysis(load_pantograph('en50318_reference'))[0]
    np.testing.assert_allclose(fit.natural_hz, truth, rtol=0.02)
    assert fit.rms_log_mag < 0.02
