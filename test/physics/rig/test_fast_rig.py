"""A fast rig (400 Hz actuator, 3 kg segment): interpolated commands, conditioned accelerometer.

The case of issue 22, part 4: actuator 0.5 ms / 400 Hz / zeta 0.6, load cell 0.4 N
noise, 8 N offset, 300 Hz; simple line at 250 km/h, 'model' predictor.
"""

from dataclasses import replace
import math

import pytest

from panto_ros.config import load_catenary, load_pantograph, read_yaml, resolve
from panto_ros.physics.params import ConfigError
from panto_ros.physics.rig import loop
from panto_ros.physics.rig.actuator import Actuator
from panto_ros.physics.rig.config import rig_from_mapping

V = 250 / 3.6
PAN, CAT = 'en50318_reference', 'simple'


def fast(rig, delay=0.0005, natural_hz=400.0, *, interface='position_velocity',
         accelerometer_filter='raw'):
    """Return the fast rig of issue 22 (the segment, the load cell, the actuator told)."""
    r = rig.with_actuator(delay=delay, natural_hz=natural_hz, damping=0.6,
                          command_interface=interface)
    return r.with_values(segment_mass=3.0, accelerometer=True,
                         accelerometer_filter=accelerometer_filter,
                         load_cell=replace(rig.load_cell, noise_rms=0.4, cutoff_hz=300.0,
                                           offset=8.0))


@pytest.fixture(scope='module')
def reference():
    return loop.reference(load_pantograph(PAN), load_catenary(CAT), speed=V)


def run(told, true=None, measured=False):
    r = loop.run_loop(load_pantograph(PAN), load_catenary(CAT), told, speed=V,
                      predictor='model', line_copy=load_catenary(CAT), true_rig=true,
                      measured_acceleration=measured)
    truth = loop.summary(r.quality('true_force'))
    reported = loop.summary(r.quality())
    return r, truth, 100.0 * (reported['s'] - truth['s']) / truth['s']


def test_an_interpolated_command_does_not_kick_the_segment(rig):
    # A ramp at 0.2 m/s, one command a millisecond: held, each step kicks the 400 Hz
    # actuator (300 m/s^2 at the 0.25 ms sub-step, 1 kN on 3 kg); as position-velocity
    # points the reference is smooth and the acceleration is the ramp's, zero.
    model = fast(rig).actuator
    peaks = {}
    for v in (None, 0.2):
        act = Actuator(model, 0.25e-3, period=1e-3)
        act.reset(0.0)
        peak = 0.0
        for k in range(60):
            t = k * 1e-3
            act.command(t, 0.2 * (t + 1e-3) if v is not None else 0.2 * (t + 0.5e-3), v)
            for _ in range(4):
                act.substep()
                if k >= 40:
                    peak = max(peak, abs(act.a))
        peaks[v] = peak
        if v is not None:
            assert act.v == pytest.approx(0.2, rel=0.01)
    assert peaks[None] > 200.0, peaks
    assert peaks[0.2] < 2.0, peaks


def test_a_point_is_reached_in_one_period_and_held(rig):
    act = Actuator(fast(rig).actuator, 0.25e-3, period=1e-3)
    act.reset(0.01)
    act.command(0.0, 0.012, 0.0)
    assert act._reference(0.0) == pytest.approx(0.01)
    assert act._reference(0.5e-3) == pytest.approx(0.011)  # the cubic's middle
    assert act._reference(1e-3) == pytest.approx(0.012)
    assert act._reference(5e-3) == pytest.approx(0.012)
    # The same point again (a driver that read nothing new) is held, not run again.
    moving = Actuator(fast(rig).actuator, 0.25e-3, period=1e-3)
    moving.reset(0.0)
    moving.command(0.0, 0.0002, 0.2)
    moving.command(1e-3, 0.0002, 0.2)
    assert moving._reference(1.5e-3) == pytest.approx(0.0002)
    with pytest.raises(ValueError, match='period'):
        Actuator(fast(rig).actuator, 0.25e-3).command(0.0, 0.01, 0.1)


def test_the_rig_config_names_a_bad_interface_or_filter():
    data = read_yaml(resolve('rigs', 'virtual'))
    data['actuator']['command_interface'] = 'torque'
    with pytest.raises(ConfigError, match='command_interface'):
        rig_from_mapping(data, 'x.yaml')
    data = read_yaml(resolve('rigs', 'virtual'))
    data['segment']['accelerometer_filter'] = 'kalman'
    with pytest.raises(ConfigError, match='accelerometer_filter'):
        rig_from_mapping(data, 'x.yaml')
    data = read_yaml(resolve('rigs', 'virtual'))
    data['actuator']['command_interface'] = 'position_velocity'
    data['segment']['accelerometer_filter'] = 'load_cell'
    r = rig_from_mapping(data, 'x.yaml')
    assert r.actuator.command_interface == 'position_velocity'
    assert r.accelerometer_filter == 'load_cell'


def test_fast_rig_told_exactly_reports_within_2_percent(rig, reference):
    # Position-velocity points and the default 300 m/s^2 acceleration limit: a held
    # command on this rig also meets the statistics, but the interpolated one is
    # closer (truth s +0.02 % against +0.46 %, reported +0.02 % against -0.56 %).
    r, truth, rep = run(fast(rig))
    err = loop.errors_pct(truth, reference)
    assert r.would_trip is None, r.would_trip
    assert abs(err['s']) < 2.0 and abs(err['max']) < 5.0 and abs(err['fm']) < 0.5, err
    assert abs(rep) < 2.0, rep
    assert abs(err['s']) < 0.25 and abs(rep) < 0.25, (err, rep)


@pytest.mark.parametrize('delay, natural_hz', [(0.0005, 320.0), (0.0015, 400.0)])
def test_a_conditioned_accelerometer_makes_a_wrong_actuator_model_harmless(
        rig, reference, delay, natural_hz):
    # Told a natural frequency 20 % low or a delay 1 ms long, the actuator model's
    # inertia estimate is wrong near the actuator's resonance, where a 3 kg segment's
    # acceleration lives, and the loop through the line (gain m w / Z = 17 at 300 Hz on
    # the simple line) goes unstable. An accelerometer through the load cell's own
    # low-pass before sampling corrects the cell exactly whatever the model.
    true = fast(rig, accelerometer_filter='load_cell')
    told = fast(rig, delay, natural_hz, accelerometer_filter='load_cell')
    r, truth, rep = run(told, true, measured=True)
    err = loop.errors_pct(truth, reference)
    assert r.would_trip is None, r.would_trip
    assert abs(err['s']) < 2.0 and abs(err['max']) < 5.0, err
    assert abs(rep) < 2.0, rep
    # Without it (the model's estimate) the same wrong model is unstable.
    if natural_hz != 400.0:
        bad, truth_bad, _ = run(fast(rig, delay, natural_hz), fast(rig))
        assert bad.would_trip is not None
        assert not math.isfinite(truth_bad['s']) or truth_bad['s'] > 5 * truth['s']
