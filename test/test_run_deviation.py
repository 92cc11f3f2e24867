"""``panto run --deviation FILE --seed N``: the plan of a line as built, without DDS.

A geometry deviation is the finite FE line as built: the plan steps it whole in both
modes (no moving window) and gives the catenary node the deviation and seed; past its
end, lockstep repeats its spans as built and realtime refuses. What no deviated run can
take (a rig among it) is refused before any node starts (exit 2, naming the culprit,
nothing written).
"""

import pytest

from panto_ros.cli import main
from panto_ros.nodes import params as node_params
from panto_ros.physics.params import ConfigError
from panto_ros.run import config as run_config
from panto_ros.run.config import RunConfig
from panto_ros.run.plan import plan_from_launch_arguments, plan_run

DEVIATED = ['--catenary', 'en50318_reference', '--deviation', 'psd_5mm', '--seed', '3']


@pytest.mark.parametrize('args, message', [
    (['--seed', '3'], '--seed 3 (seed: 3) draws a geometry deviation: give --deviation FILE'),
    (['--catenary', 'en50318_reference', '--deviation', 'no_such_deviation'],
     "--deviation no_such_deviation (deviation: no_such_deviation): no deviation config "
     "named 'no_such_deviation'; shipped: ['psd_5mm']"),
    (['--catenary', 'en50318_reference', '--deviation', '/no/such/deviation.yaml'],
     '/no/such/deviation.yaml: no such file'),
    (['--deviation', 'psd_5mm', '--seed', '3'],  # the shipped default line: simple
     "the 'simple' catenary model does not take a geometry deviation"),
    (['--catenary', 'en50318_modal_window', '--deviation', 'psd_5mm', '--seed', '3'],
     "the 'modal_window' catenary model does not take a geometry deviation"),
    (['--catenary', 'en50318_overlap', '--deviation', 'psd_5mm', '--seed', '3'],
     'is not applied to a line with overlaps (line.overlap)'),
    ([*DEVIATED, '--duration', '20'],
     "duration 20 s at 250 km/h would run 1388.9 m, past the end of the 600 m line "
     "'en50318_reference' (600.0 m from 0 m): with the geometry deviation 'psd_5mm' it is "
     'the finite FE line as built, whose spans are not repeated in realtime mode'),
    ([*DEVIATED, '--duration', '20'], 'at most 8.640 s, or --mode lockstep'),
    # rig_bridge's shadow copy of the FE line is corrupted by its own predictions
    # (compensation.LinePredictor, a shallow snapshot): plan._check_rig_deviation.
    ([*DEVIATED, '--duration', '2', '--rig', 'virtual'], '--rig virtual with --deviation '
     "psd_5mm (rig:, deviation:): refused. A line as built is the finite FE line, and "
     "rig_bridge's shadow copy of it"),
    (['--catenary', 'en50318_reference', '--deviation', 'psd_5mm', '--seed', '-1'],
     '--seed must be in [0, 2.14748e+09], got -1'),
])
def test_what_no_deviated_run_takes_exits_2_naming_it(tmp_path, monkeypatch, capsys, args,
                                                      message):
    monkeypatch.chdir(tmp_path)
    assert main(['run', *args, '--bag', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('panto run: configuration error: ') and message in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written, no node started


def test_a_deviation_as_a_node_parameter_is_refused(tmp_path):
    for node in ('catenary', 'rig_bridge'):
        cfg = RunConfig(catenary='en50318_reference', duration=1.0, bag=str(tmp_path / 'b'),
                        params={node: {'deviation': 'psd_5mm', 'seed': 3}})
        with pytest.raises(ConfigError, match=f"params: {node}: deviation, seed: the "
                           "geometry deviation is the run's own"):
            plan_run(cfg, tmp_path / 'p')
    assert not (tmp_path / 'p').exists()


@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_the_line_as_built_is_stepped_whole_in_both_modes(tmp_path, mode):
    cfg = RunConfig(mode=mode, catenary='en50318_reference', deviation='psd_5mm', seed=3,
                    duration=2.0, bag=str(tmp_path / 'b'))
    plan = plan_run(cfg, tmp_path / 'p')
    cat = plan.node('catenary').parameters
    assert 'line_overrides' not in cat  # no window.moving, no line.repeat
    assert (cat['deviation'], cat['seed']) == ('psd_5mm', 3)
    assert plan.line_length == 600.0 and plan.steps == 2000
    assert any("as built (deviation 'psd_5mm', seed 3)" in n and 'stepped whole' in n
               for n in plan.notes), plan.notes
    assert node_params.validate('catenary', cat) == []
    # The ideal line keeps its moving window in realtime.
    ideal = plan_run(RunConfig(mode=mode, catenary='en50318_reference', duration=2.0,
                               bag=str(tmp_path / 'b')), tmp_path / 'q')
    assert ideal.node('catenary').parameters.get('line_overrides') == (
        ['window.moving=true'] if mode == 'realtime' else None)
    # Past its end: lockstep repeats the spans as built (the moving window takes the
    # track's deviation); realtime refuses it (test_what_no_deviated_run_takes...).
    if mode == 'lockstep':
        far = plan_run(RunConfig(mode=mode, catenary='en50318_reference', deviation='psd_5mm',
                                 seed=3, duration=20.0, bag=str(tmp_path / 'b')), tmp_path / 's')
        far_cat = far.node('catenary').parameters
        assert far_cat['line_overrides'] == ['line.repeat=true']
        assert (far_cat['deviation'], far_cat['seed']) == ('psd_5mm', 3)
        assert far.steps == 20000
        assert any('its spans repeated without end' in n and 'deviation' in n
                   for n in far.notes), far.notes
    # No duration: the rest of the line, never past its end.
    whole = plan_run(RunConfig(mode=mode, catenary='en50318_reference', deviation='psd_5mm',
                               seed=3, bag=str(tmp_path / 'b')), tmp_path / 'r')
    assert whole.steps == 8640


def test_launch_arguments_take_the_deviation(tmp_path):
    values = {name: '' for name in run_config.LAUNCH_ARGUMENTS}
    values.update(mode='lockstep', duration='2', bag=str(tmp_path / 'b'), record='false',
                  catenary='en50318_reference', deviation='psd_5mm', seed='3')
    plan = plan_from_launch_arguments(values, tmp_path / 'l')
    cat = plan.node('catenary').parameters
    assert (cat['deviation'], cat['seed']) == ('psd_5mm', 3)
    with pytest.raises(ConfigError, match='launch argument seed:=x must be an integer'):
        plan_from_launch_arguments({**values, 'seed': 'x'}, tmp_path / 'x')
    with pytest.raises(ConfigError, match='--seed 3 .* draws a geometry deviation'):
        plan_from_launch_arguments({**values, 'deviation': ''}, tmp_path / 'y')


def test_run_config_file_takes_the_deviation(tmp_path):
    path = tmp_path / 'run.yaml'
    path.write_text('catenary: en50318_reference\ndeviation: psd_5mm\nseed: 3\n')
    cfg = run_config.load_run_config(path)
    assert (cfg.deviation, cfg.seed) == ('psd_5mm', 3)
    shipped = run_config.load_run_config()
    assert shipped.deviation is None and shipped.seed is None
    path.write_text('seed: 3.5\n')
    with pytest.raises(ConfigError, match="run.yaml: 'seed' must be an integer"):
        run_config.load_run_config(path)


def test_node_tables_refuse_a_seed_without_a_deviation():
    for node in ('catenary', 'rig_bridge'):
        assert node_params.validate(node, {'seed': 3}) == [
            f'{node}: seed=3 draws a geometry deviation: give the deviation parameter too']
        assert node_params.validate(node, {'deviation': 'psd_5mm', 'seed': 3}) == []
        assert node_params.validate(node, {'deviation': 'psd_5mm'}) == []
        assert node_params.validate(node, {'seed': -2})
