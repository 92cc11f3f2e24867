"""Force estimate, compensation and the batch rig loop."""

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.params import ConfigError
from panto_ros.physics.rig import loop
from panto_ros.physics.rig.bridge import BridgeCore
from panto_ros.physics.rig.compensation import LinePredictor
from panto_ros.physics.rig.config import rig_from_mapping
from panto_ros.physics.rig.envelope import Move
from panto_ros.physics.rig.plant import VirtualRig

V = 250 / 3.6


def test_inertia_corrected_force_while_the_segment_moves(rig):
    # Out of contact, the segment ramps at a steady speed: the contact force is zero,
    # while the load cell reads the weight, the offset and the saw-tooth inertia of a
    # held command (a few tens of N at 2 kg).
    rig = rig.with_values(load_cell=rig.load_cell.__class__(12.0, 0.0, 500.0))
    vr = VirtualRig(load_pantograph('en50318_reference'), rig, 1e-3)
    core = BridgeCore(rig, 1e-3, predictor='taylor')
    core.configure()
    s = vr.reset(rig.park)
    while core.phase == 'taring':
        core.on_sample(s.t, s.load_cell, s.z, s.v)
        s = vr.step(core.next_command())
    assert core.estimator.tare == pytest.approx(12.0 - 2.0 * 9.80665, abs=1e-6)
    m = Move(rig.park, rig.limits.stroke[1] - 0.01, 0.04, 1e-3)
    raw, est = [], []
    while not m.done:
        u = m.next()
        core.estimator.commanded(s.t, u)
        s = vr.step(u)
        raw.append(s.load_cell - core.estimator.tare)
        est.append(core.estimator.force(s.load_cell, s.t, s.z, s.v))
    assert max(abs(r) for r in raw) > 2.0  # what an uncorrected cell reads
    assert max(abs(f) for f in est) < 0.05


def test_prediction_leaves_the_shadow_line_as_it_was():
    a = LinePredictor(load_catenary('en50318_modal_window'), V, 1e-3)
    b = LinePredictor(load_catenary('en50318_modal_window'), V, 1e-3)
    a.start(120.0)
    b.start(120.0)
    for k in range(60):
        f = 120.0 + 10 * np.sin(k / 20)
        za = a.sent(f)
        zb = b.sent(f)
        a.predict(0.005, *za)
        # exact: the same code in this process; a prediction that left any state behind
        # in the line would show
        assert za == zb
    assert a.side.catenary.wire() == b.side.catenary.wire()


def test_compensation_restores_the_loop_on_the_simple_line(rig):
    # The whole simple line at 250 km/h, 5 ms delay, 40 Hz. The raw (unfiltered) force
    # and the envelope matter as much as the 20 Hz statistics: the 'line' predictor
    # meets those (s -0.2 %) while the segment chatters above 20 Hz and would trip the
    # velocity limit at 0.14 s; the 'model' predictor keeps the rig inside the envelope.
    pan, cat = 'en50318_reference', 'simple'
    ref = loop.reference(load_pantograph(pan), load_catenary(cat), speed=V)
    r = loop.fidelity_case_rig(rig, 0.005, 40.0)
    out, runs = {}, {}
    for pred in ('none', 'model'):
        run = loop.run_loop(load_pantograph(pan), load_catenary(cat), r, speed=V,
                            predictor=pred, line_copy=load_catenary(cat))
        runs[pred] = run
        out[pred] = loop.errors_pct(loop.summary(run.quality()), ref)
    model = runs['model']
    assert model.would_trip is None, model.would_trip
    assert abs(out['model']['s']) < 2.0 and abs(out['model']['fm']) < 0.5, out
    assert abs(out['model']['max']) < 5.0, out
    raw_ref = loop.simulate(load_pantograph(pan), load_catenary(cat), speed=V).force
    assert np.std(model.force) == pytest.approx(np.std(raw_ref), rel=0.05)
    assert abs(out['none']['s']) > 20.0, out


def test_measured_acceleration_corrects_the_load_cell(rig):
    # An accelerometer on the segment (rig config segment.accelerometer): the loop stays
    # faithful, if less than with the actuator model's estimate, since 1 kHz samples of
    # the acceleration miss the within-period saw-tooth the cell's low-pass sees
    # (measured here: s +3.0 % against +0.09 %).
    pan, cat = 'en50318_reference', 'simple'
    ref = loop.reference(load_pantograph(pan), load_catenary(cat), speed=V)
    run = loop.run_loop(load_pantograph(pan), load_catenary(cat), rig, speed=V,
                        predictor='model', line_copy=load_catenary(cat),
                        measured_acceleration=True)
    err = loop.errors_pct(loop.summary(run.quality()), ref)
    assert run.would_trip is None
    assert abs(err['fm']) < 0.5 and abs(err['s']) < 5.0, err


@pytest.mark.parametrize('kmh', [5.0, 60.0])
def test_model_predictor_is_stable_at_low_speed(rig, kmh):
    # A rig ramps the train speed up from rest: the loop must hold at every speed
    # (the 'line' predictor would trip the velocity limit here within 0.2 s).
    v = kmh / 3.6
    run = loop.run_loop(load_pantograph('en50318_reference'), load_catenary('simple'), rig,
                        speed=v, predictor='model', distance=1.5 * v, x0=100.0,
                        line_copy=load_catenary('simple'))
    assert run.would_trip is None, run.would_trip
    assert np.std(run.force) < 6.0


def test_model_predictor_starts_from_the_present_force(rig):
    # The first commands after the loop closes: no jump (a pantograph model that had
    # not seen a sample predicted zero force and commanded the segment 4 mm off).
    r = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'), rig,
                     speed=V, steps=30, line_copy=load_catenary('simple'), command_lag=1)
    assert r['trip'] is None
    assert np.max(np.abs(r['force'][:12] - r['t0_force'])) < 6.0, r['force'][:12]


def test_the_bridge_counts_on_the_lag_the_echo_measures(rig):
    # Every command acts two ticks after its sample where the bridge counts on one (a
    # loaded realtime host: 91-100 % of them did). Counted on, the loop is the one
    # whose bridge was told 2; left at 1, the model predictor's horizon is a
    # millisecond short and s grows by about 40 % (measured 18.41 N against 13.06 N).
    def s_of(**kw):
        r = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'), rig,
                         speed=V, steps=6000, line_copy=load_catenary('simple'), **kw)
        assert r['trip'] is None
        return r, r['force'][3000:]
    told, f_told = s_of(command_lag=2)
    adapted, f_adapted = s_of(command_lag=1, true_command_lag=2, echo=True, adapt_lag=True)
    lat = adapted['watch']['command_latency']
    assert adapted['command_lag'] == 2
    assert [(c['from_ticks'], c['to_ticks']) for c in lat['lag_changes']] == [(1, 2)]
    assert lat['adapting'] and lat['on_time_ticks'] == 2 and lat['late_fraction'] == 0.0
    assert adapted['watch']['degraded_reasons'] == []
    np.testing.assert_allclose(f_adapted, f_told, atol=1e-4)
    fixed, f_fixed = s_of(command_lag=1, true_command_lag=2, echo=True)
    assert fixed['command_lag'] == 1 and fixed['watch']['command_latency']['lag_changes'] == []
    assert f_fixed.std() > 1.3 * f_told.std()
    assert fixed['watch']['degraded_reasons'][0].startswith('commands late: 100.0%')


def test_session_goes_through_the_whole_procedure(rig):
    fast = rig.with_values(tare_samples=20, predictor='taylor',
                           load_cell=rig.load_cell.__class__(12.0, 0.0, 500.0)
                           ).with_actuator(delay=0.001, natural_hz=60.0)
    r = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'), fast,
                     speed=V, steps=500)
    assert r['phase'] == 'running' and r['trip'] is None
    assert r['tare'] == pytest.approx(12.0 - 2.0 * 9.80665, abs=1e-6)
    # The static force of the reference pantograph (120 N uplift, 50 N/m frame spring).
    assert r['t0_force'] == pytest.approx(120.0, abs=3.0)
    assert 80.0 < r['force'].mean() < 160.0


def test_rig_config_errors_name_the_key(rig, tmp_path):
    import yaml

    from panto_ros.config import read_yaml, resolve
    data = read_yaml(resolve('rigs', 'virtual'))
    data['ramps']['park'] = 0.5
    with pytest.raises(ConfigError, match='ramps.park'):
        rig_from_mapping(data, 'x.yaml')
    data = read_yaml(resolve('rigs', 'virtual'))
    data['ramps']['park_velocity'] = 2.0
    with pytest.raises(ConfigError, match='park_velocity'):
        rig_from_mapping(data, 'x.yaml')
    data = read_yaml(resolve('rigs', 'virtual'))
    data['limits']['bogus'] = 1
    with pytest.raises(ConfigError, match='bogus'):
        rig_from_mapping(data, 'x.yaml')
    (tmp_path / 'r.yaml').write_text(yaml.safe_dump({'source': 'x'}))
    with pytest.raises(ConfigError, match='actuator'):
        from panto_ros.config import load_rig
        load_rig(str(tmp_path / 'r.yaml'))


def test_the_train_speed_ramps_over_the_configured_distance():
    from panto_ros.physics.simulation import CatenarySide
    line = CatenarySide(load_catenary('simple'), V, 1e-3, 0.0, ramp=50.0)
    t_ramp = 2 * 50.0 / V
    n = int(round(t_ramp / 1e-3))
    assert line.position_at(n) == pytest.approx(50.0, abs=1e-9)
    assert line.position_at(n // 2) == pytest.approx(12.5, abs=1e-9)  # s = a t^2 / 2
    assert line.position_at(n + 1000) == pytest.approx(50.0 + V * 1.0, abs=1e-9)
    line.n = n // 2
    assert line.speed_now == pytest.approx(V / 2, rel=1e-3)
