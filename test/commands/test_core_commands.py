"""panto modes / simulate / validate through the CLI entry point."""

import json

import pytest

from panto_ros.cli import main


def test_modes_json(capsys):
    assert main(['modes', '--pantograph', 'ec160_two_mass', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    w2 = [m['omega_squared'] for m in out['modes']]
    assert w2 == pytest.approx([0.877, 1236.74], rel=0.005)


def test_simulate_json_keys_and_csv(capsys, tmp_path):
    csv = tmp_path / 'run.csv'
    assert main(['simulate', '--pantograph', 'en50318_reference', '--speed', '250',
                 '--distance', '180', '--json', '--output', str(csv)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
                'loss_of_contact_percent', 'samples'):
        assert key in out
    assert out['samples'] > 0
    lines = csv.read_text().splitlines()
    assert lines[0].startswith('time_s,position_m,contact_force_n')
    assert len(lines) == 1 + round(180 / (250 / 3.6) / 1e-3)


def test_simulate_text(capsys):
    assert main(['simulate', '--pantograph', 'dsa380_three_mass', '--speed', '200',
                 '--distance', '120']) == 0
    assert 'Fm' in capsys.readouterr().out


def test_simulate_bad_config_exits_2(capsys, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('model: lumped\nsource: x\nparameters: {masses: [1.0]}\n')
    assert main(['simulate', '--pantograph', str(bad), '--speed', '100']) == 2
    assert 'bad.yaml' in capsys.readouterr().err


def test_validate_json(capsys):
    assert main(['validate', 'ec160', '--json']) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows and {'case', 'reference', 'computed', 'tolerance', 'status',
                     'note'} <= set(rows[0])


def test_validate_unknown_case(capsys):
    assert main(['validate', 'nonesuch']) == 2


def test_simulate_with_a_deviation_and_a_seed(capsys):
    argv = ['simulate', '--pantograph', 'en50318_reference', '--catenary',
            'en50318_reference', '--speed', '300', '--distance', '50', '--window', '20', '50',
            '--deviation', 'psd_5mm', '--json']
    outs = []
    for seed in ('4', '4'):     # seeds that differ: test_deviation.py
        assert main([*argv, '--seed', seed]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0]['deviation'] == {'file': 'psd_5mm', 'seed': 4}
    assert outs[0]['s'] == outs[1]['s'] and outs[0]['max'] == outs[1]['max']
    assert main(argv[:9] + ['--seed', '4']) == 2
    assert '--seed draws a geometry deviation' in capsys.readouterr().err
    assert main(['simulate', '--pantograph', 'en50318_reference', '--speed', '300',
                 '--deviation', 'psd_5mm', '--seed', '1']) == 2
    assert "the 'simple' catenary model does not take a geometry deviation" in \
        capsys.readouterr().err
