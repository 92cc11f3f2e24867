"""``panto rig frf`` and ``panto rig fit``: the files they write and read."""

import json

import numpy as np
import pytest
import yaml

from panto_ros.cli import main
from panto_ros.config import load_pantograph
from panto_ros.physics.modes import modal_analysis
from panto_ros.physics.rig import pantograph_id as pid


def exact_measurement(path, pantograph='en50318_reference'):
    """Write a `rig frf` file of a model's exact response (what a noise-free rig measures)."""
    p = load_pantograph(pantograph)
    freqs = np.geomspace(0.3, 20.0, 12)
    d = pid.segment_stiffness(p.masses, p.stiffness, p.damping, freqs, 50_000.0)
    z = np.full(freqs.size, 0.002 + 0j)
    meas = pid.FrfMeasurement(freqs, z, -d * z, np.zeros(freqs.size), 118.5, 0.0, 2.0, 500.0,
                              info={'rig': 'virtual', 'virtual_pantograph': pantograph})
    path.write_text(yaml.safe_dump(meas.as_dict()))
    return meas


def test_fit_writes_a_pantograph_config_that_loads(tmp_path, capsys):
    src, out = tmp_path / 'm.yaml', tmp_path / 'fitted.yaml'
    exact_measurement(src)
    assert main(['rig', 'fit', str(src), '-o', str(out), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert max(abs(e) for e in report['natural_frequency_errors_pct']) < 0.1, report
    cfg = yaml.safe_load(out.read_text())
    assert cfg['model'] == 'lumped'
    assert cfg['source'].startswith(f'fitted by panto rig fit from {src}')
    assert 'residual rms' in cfg['source']
    fitted = load_pantograph(str(out))  # what the bridge's pantograph parameter does
    assert modal_analysis(fitted)[0] == pytest.approx(
        modal_analysis(load_pantograph('en50318_reference'))[0], rel=1e-3)
    # the static force reproduces the measured 118.5 N at z0 = 0
    x = fitted.static_state(0.0, 50_000.0)
    assert 50_000.0 * x[fitted.n - 1] == pytest.approx(118.5, rel=1e-6)


def test_fit_refuses_to_overwrite_and_names_a_bad_file(tmp_path, capsys):
    src, out = tmp_path / 'm.yaml', tmp_path / 'fitted.yaml'
    exact_measurement(src)
    out.write_text('x')
    assert main(['rig', 'fit', str(src), '-o', str(out)]) == 2
    assert '--overwrite' in capsys.readouterr().err
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'frequency_hz': [1, 2, 3]}))
    assert main(['rig', 'fit', str(bad), '-o', str(tmp_path / 'o.yaml')]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and 'segment_z_m' in err


def test_frf_on_the_virtual_rig_writes_the_measurement(tmp_path, capsys):
    # A short band (4 frequencies about the head's mode) keeps this test quick.
    out = tmp_path / 'm.yaml'
    assert main(['rig', 'frf', str(out), '--fmin', '3', '--fmax', '12', '--points', '4']) == 0
    text = capsys.readouterr().out
    assert 'static force' in text and 'wrote' in text
    meas = pid.FrfMeasurement.from_dict(yaml.safe_load(out.read_text()))
    assert meas.freqs.size == 4 and meas.settled.all()
    p = load_pantograph('en50318_reference')
    exact = pid.segment_stiffness(p.masses, p.stiffness, p.damping, meas.freqs, 50_000.0)
    # load-cell noise 0.5 N, offset 12 N, 500 Hz low-pass on: within a few per cent
    assert np.max(np.abs(meas.stiffness / exact - 1.0)) < 0.05
    assert main(['rig', 'frf', str(tmp_path / 'n.yaml'), '--z0', '0.5']) == 2
    assert 'z0' in capsys.readouterr().err


def test_fit_refuses_a_chain_with_more_bodies_than_the_response_shows(tmp_path, capsys):
    # en50318_reference is two masses: a third fits the response with a body the data
    # do not show (measured: noise-free, 0.11 kg on 9e5 N/m, a mode at 457 Hz; from the
    # virtual rig, 500 kg on 7e5 N/m, on the search's bound, and 1.7 MN of uplift).
    src, out = tmp_path / 'm.yaml', tmp_path / 'f3.yaml'
    exact_measurement(src)
    assert main(['rig', 'fit', str(src), '-o', str(out), '--masses', '3']) == 2
    err = capsys.readouterr().err
    assert 'degenerate' in err and 'Hz, above twice' in err and '--masses 2' in err
    assert not out.exists()


# --- over the nodes: the plan (nothing started) ----------------------------------------

def test_frf_over_external_hardware_plans_the_bridge_alone(tmp_path):
    from panto_ros.run.plan import FrfRequest, plan_frf
    out = tmp_path / 'm.yaml'
    plan = plan_frf(FrfRequest(out=out, hardware='external', mode='realtime', fmin=1.0,
                               fmax=10.0, points=5), tmp_path / 'work')
    assert [n.name for n in plan.nodes] == ['recorder', 'rig_bridge']
    assert plan.hardware == 'external'
    assert plan.hardware_topics == ('/rig/load_cell', '/rig/actuator/state')
    assert plan.finishers == ('rig_bridge',) and plan.stop_order[0] == 'rig_bridge'
    bridge = plan.node('rig_bridge').parameters
    assert bridge['task'] == 'frf' and bridge['frf_path'] == str(out)
    assert (bridge['frf_fmin'], bridge['frf_fmax'], bridge['frf_points']) == (1.0, 10.0, 5)
    assert bridge['exit_on_trip'] and bridge['exit_when_parked'] and bridge['autostart']
    # The rig's controller and the recorder take the commands before the bridge tares.
    assert 'rig/actuator/command>=2' in bridge['wait_for']
    assert plan.bag == tmp_path / 'm_bag'
    assert plan.rig_report_path == tmp_path / 'm_bag' / 'rig_report.json'
    virtual = plan_frf(FrfRequest(out=out, hardware='virtual', record=False),
                       tmp_path / 'work2')
    assert [n.name for n in virtual.nodes] == ['virtual_rig', 'rig_bridge']
    assert 'rig/actuator/command>=1' in virtual.node('rig_bridge').parameters['wait_for']


def test_frf_over_the_nodes_refuses_bad_options_before_starting(tmp_path, capsys):
    out = tmp_path / 'm.yaml'
    args = ['rig', 'frf', str(out), '--hardware', 'external']
    assert main([*args, '--true-rig', 'virtual']) == 2
    assert "--true-rig is the batch path's" in capsys.readouterr().err
    assert main([*args, '--points', '2']) == 2
    assert "'frf_points'" in capsys.readouterr().err
    assert main([*args, '--z0', '0.12']) == 2
    assert 'panhead stop' in capsys.readouterr().err
    out.write_text('x')
    assert main(args) == 2
    assert '--overwrite' in capsys.readouterr().err
