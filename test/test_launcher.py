"""panto run's plan and process handling, without DDS."""

import math
import os
from pathlib import Path
import signal
import sys
from threading import Event

import pytest
import yaml

from panto_ros.nodes import params as node_params
from panto_ros.physics.params import ConfigError
from panto_ros.run import config as run_config
from panto_ros.run import outcome as run_outcome
from panto_ros.run import plan as run_plan
from panto_ros.run.config import RunConfig, check_value, load_run_config
from panto_ros.run.exits import EXIT_SIGINT, EXIT_SIGTERM, Outcome, describe_exit
from panto_ros.run.plan import (
    NodeSpec,
    RunPlan,
    discovery_env,
    plan_from_launch_arguments,
    plan_run,
    steps_for,
)
from panto_ros.run.processes import Launcher, child_env

ROOT = Path(__file__).resolve().parents[1]


def test_default_run_config_is_the_shipped_hil_yaml():
    cfg = load_run_config()
    assert cfg.pantograph == 'en50318_reference' and cfg.catenary == 'simple'
    assert cfg.mode == 'realtime' and cfg.duration is None and cfg.record


def test_run_config_errors_name_file_and_key(tmp_path):
    bad = tmp_path / 'run.yaml'
    bad.write_text('mode: fast\n')
    with pytest.raises(ConfigError, match=r"run.yaml: 'mode' must be one of"):
        load_run_config(bad)
    bad.write_text('speed: 3\n')
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['speed'\]"):
        load_run_config(bad)
    bad.write_text('params: {simulator: {a: 1}}\n')
    with pytest.raises(ConfigError, match='unknown node'):
        load_run_config(bad)


def test_steps_whole_line_and_refusal():
    cfg = RunConfig(speed_kmh=250.0)
    steps, duration = steps_for(cfg, 600.0)
    assert steps == 8640 and duration == pytest.approx(8.64)
    cfg.duration = 5.0
    assert steps_for(cfg, 600.0) == (5000, 5.0)
    cfg.duration = 9.0
    with pytest.raises(ConfigError, match='past the end of the line'):
        steps_for(cfg, 600.0)


def test_plan_parameter_files(tmp_path):
    cfg = RunConfig(mode='lockstep', duration=2.0, bag=str(tmp_path / 'b'), record=False,
                    params={'quality_monitor': {'window_length': 30.0}})
    plan = plan_run(cfg, tmp_path / 'p', line_length=600.0)
    names = [n.name for n in plan.nodes]
    assert names == ['quality_monitor', 'catenary', 'pantograph_sim']
    sim = plan.nodes[-1]
    assert sim.params_files[0] == ROOT / 'config' / 'params' / 'pantograph_sim.yaml'
    gen = yaml.safe_load(sim.params_files[1].read_text())['pantograph_sim']['ros__parameters']
    assert gen['mode'] == 'lockstep' and gen['duration_s'] == 2.0
    # The monitor's geometry subscription says its readers hear both streams.
    assert gen['wait_for'] == ['contact_force>=2', '/line/geometry>=1']
    cat = yaml.safe_load(plan.nodes[1].params_files[1].read_text())['catenary']
    assert cat['ros__parameters']['wait_for'] == ['train/odometry>=1', 'wire/excitation>=1',
                                                  '/line/geometry>=1']
    assert gen['report_path'] == str(tmp_path / 'b' / 'loop_report.json')
    assert cat['ros__parameters']['report_path'] == str(tmp_path / 'b' / 'line_report.json')
    mon = yaml.safe_load(plan.nodes[0].params_files[1].read_text())
    assert mon['quality_monitor']['ros__parameters']['window_length'] == 30.0
    argv = sim.argv()
    assert argv[:4] == [sys.executable, '-m', 'panto_ros.nodes.pantograph_sim', '--ros-args']
    assert argv.count('--params-file') == 2
    # The shipped files are valid ROS parameter files for the node they name.
    for node in ('pantograph_sim', 'catenary', 'quality_monitor', 'recorder'):
        data = yaml.safe_load((ROOT / 'config' / 'params' / f'{node}.yaml').read_text())
        assert list(data) == [node] and 'ros__parameters' in data[node]


def test_plan_with_recorder_waits_for_it(tmp_path):
    pytest.importorskip('panto_ros.nodes.recorder')
    cfg = RunConfig(mode='lockstep', duration=1.0, bag=str(tmp_path / 'b'))
    plan = plan_run(cfg, tmp_path / 'p', line_length=600.0)
    assert [n.name for n in plan.nodes][0] == 'recorder'
    sim = plan.nodes[-1].parameters
    assert sim['wait_for'] == ['contact_force>=3', 'panhead/state>=1', '/clock>=1',
                               '/line/geometry>=2']
    cat = plan.nodes[-2].parameters
    assert cat['wait_for'] == ['train/odometry>=2', 'wire/excitation>=2', '/line/geometry>=2']
    # The recorder subscribes the line geometry only once it records every loop stream.
    assert plan.nodes[0].parameters == {
        'bag': str(tmp_path / 'b'), 'overwrite': False, 'run_id': plan.run_id,
        'start_topics': ['/contact_force', '/panhead/state', '/wire/excitation',
                         '/train/odometry', '/clock'], 'hold_topics': ['/line/geometry']}
    # One run id for every node of the run, a new one for the next run.
    assert plan.run_id and {n.parameters['run_id'] for n in plan.nodes} == {plan.run_id}
    assert plan_run(cfg, tmp_path / 'q', line_length=600.0).run_id != plan.run_id


def test_plan_refuses_existing_bag(tmp_path):
    (tmp_path / 'b').mkdir()
    cfg = RunConfig(duration=1.0, bag=str(tmp_path / 'b'))
    with pytest.raises(ConfigError, match='exists'):
        plan_run(cfg, tmp_path / 'p', line_length=600.0)


def test_child_env_keeps_the_parent_environment(monkeypatch):
    monkeypatch.setenv('LD_LIBRARY_PATH', '/opt/ros/lib')
    monkeypatch.delenv('OPENBLAS_NUM_THREADS', raising=False)
    env = child_env()
    assert env['LD_LIBRARY_PATH'] == '/opt/ros/lib'
    assert env['OPENBLAS_NUM_THREADS'] == '1'
    assert str(ROOT) in env['PYTHONPATH'].split(os.pathsep)


def test_describe_exit():
    assert describe_exit(-signal.SIGKILL) == 'killed by SIGKILL'
    assert describe_exit(2) == 'exit code 2 (configuration error)'
    assert describe_exit(None) == 'still running'


def _script(tmp_path, name, body):
    mod = tmp_path / f'{name}.py'
    mod.write_text(body)
    return NodeSpec(name, name, [], {})


def test_launcher_reports_a_dead_node_and_stops_the_rest(tmp_path, monkeypatch):
    monkeypatch.setenv('PYTHONPATH', str(tmp_path))
    sleeper = ('import signal, sys, time\n'
               'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n'
               'print("up", flush=True)\n'
               'while True: time.sleep(0.05)\n')
    specs = [_script(tmp_path, 'sleepy', sleeper),
             _script(tmp_path, 'crashy', 'import sys; print("bye", flush=True); sys.exit(3)')]
    for s in specs:  # plain scripts: no --ros-args
        s.argv = (lambda m=s.module: [sys.executable, '-m', m])
    lines = []
    launcher = Launcher(specs, echo=lines.append, stop_timeout=5)
    launcher.start()
    outcome, node, code = launcher.wait('sleepy', timeout=30, interrupted=Event())
    assert (outcome, node, code) == (Outcome.DIED, 'crashy', 3)
    codes = launcher.stop(order=('sleepy', 'crashy'))
    assert codes == {'sleepy': 0, 'crashy': 3}
    assert '[crashy] bye' in lines


def test_a_run_past_the_end_of_the_line_repeats_its_spans(tmp_path):
    import math
    cfg = RunConfig(duration=600.0, speed_kmh=300.0, bag=str(tmp_path / 'b'))
    plan = plan_run(cfg, tmp_path / 'p', line_length=600.0)
    assert plan.steps == 600_000
    assert math.isinf(plan.line_length)
    assert plan.node('catenary').parameters['line_overrides'] == ['line.repeat=true']
    assert any('line.repeat' in n for n in plan.notes)
    # Within the line: as configured.
    short = plan_run(RunConfig(duration=2.0, bag=str(tmp_path / 'c')), tmp_path / 'q',
                     line_length=600.0)
    assert 'line_overrides' not in short.node('catenary').parameters
    assert short.line_length == 600.0


def test_an_endless_line_needs_a_duration(tmp_path):
    with pytest.raises(ConfigError, match='never ends'):
        plan_run(RunConfig(bag=str(tmp_path / 'b')), tmp_path / 'p', line_length=math.inf)


def test_fe_line_runs_as_its_moving_window_in_realtime(tmp_path):
    for mode, want in (('realtime', ['window.moving=true']), ('lockstep', None)):
        cfg = RunConfig(mode=mode, catenary='en50318_reference', duration=2.0,
                        bag=str(tmp_path / mode))
        plan = plan_run(cfg, tmp_path / f'p_{mode}', line_length=600.0)
        assert plan.node('catenary').parameters.get('line_overrides') == want, mode
    # The run config's own choice wins.
    cfg = RunConfig(catenary='en50318_reference', duration=2.0, bag=str(tmp_path / 'x'),
                    params={'catenary': {'line_overrides': ['window.moving=false']}})
    plan = plan_run(cfg, tmp_path / 'px', line_length=600.0)
    assert plan.node('catenary').parameters['line_overrides'] == ['window.moving=false']


def test_given_line_overrides_keep_the_runs_own(tmp_path):
    # A run config that tunes the window and runs past the end of the line: the line
    # still repeats (a given list used to replace the run's own, and the line ended at
    # 600 m while the plan counted on an endless one).
    cfg = RunConfig(catenary='en50318_reference', duration=30.0, speed_kmh=300.0,
                    bag=str(tmp_path / 'a'),
                    params={'catenary': {'line_overrides': ['window.tail_spans=0']}})
    plan = plan_run(cfg, tmp_path / 'pa')
    assert math.isinf(plan.line_length) and plan.steps == 30_000
    assert plan.node('catenary').parameters['line_overrides'] == [
        'line.repeat=true', 'window.moving=true', 'window.tail_spans=0']
    # A given line.repeat makes a long run legitimate (it was refused: "past the end").
    cfg = RunConfig(catenary='en50318_reference', duration=30.0, speed_kmh=300.0,
                    bag=str(tmp_path / 'b'),
                    params={'catenary': {'line_overrides': ['line.repeat=true']}})
    plan = plan_run(cfg, tmp_path / 'pb')
    assert math.isinf(plan.line_length)
    assert plan.node('catenary').parameters['line_overrides'] == [
        'window.moving=true', 'line.repeat=true']


def test_plan_counts_the_recorder_only_on_topics_it_records(tmp_path):
    pytest.importorskip('panto_ros.nodes.recorder')
    cfg = RunConfig(mode='lockstep', duration=1.0, bag=str(tmp_path / 'b'),
                    params={'recorder': {'exclude': ['/clock', '/panhead/*']}})
    plan = plan_run(cfg, tmp_path / 'p', line_length=600.0)
    assert plan.nodes[-1].parameters['wait_for'] == ['contact_force>=3', '/line/geometry>=2']
    assert plan.nodes[0].parameters['start_topics'] == ['/contact_force', '/wire/excitation',
                                                        '/train/odometry']
    cfg.params = {'recorder': {'topics': ['contact_force']}}
    plan = plan_run(cfg, tmp_path / 'p', line_length=600.0)
    assert plan.nodes[-2].parameters['wait_for'] == ['train/odometry>=1',
                                                     'wire/excitation>=1', '/line/geometry>=1']
    assert plan.nodes[-1].parameters['wait_for'] == ['contact_force>=3', '/line/geometry>=1']
    assert plan.nodes[0].parameters['start_topics'] == ['/contact_force']


def test_run_fields_keep_the_nodes_ranges():
    # One speed range for every node and the run; the run refuses 0 (no moving train).
    for node in ('catenary', 'pantograph_sim'):
        assert node_params.TABLES[node]['speed_kmh'].range == (0.0, run_config.SPEED_KMH_MAX)
        assert node_params.TABLES[node]['rate_hz'].range == run_config.RATE_HZ_RANGE
    assert check_value('speed_kmh', run_config.SPEED_KMH_MAX) == run_config.SPEED_KMH_MAX
    assert check_value('speed_kmh', 250) == 250.0 and isinstance(check_value('rate_hz', 10),
                                                                  float)


@pytest.mark.parametrize('name, value, message', [
    ('speed_kmh', float('nan'), '--x must be a finite number, got nan'),
    ('speed_kmh', 0.0, r'--x must be in \(0, 600\], got 0'),
    ('speed_kmh', 600.5, r'--x must be in \(0, 600\], got 600.5'),
    ('rate_hz', 0.0, r'--x must be in \[10, 20000\], got 0'),
    ('rate_hz', -5.0, r'--x must be in \[10, 20000\], got -5'),
    ('duration', float('inf'), '--x must be a finite number, got inf'),
    ('substeps', 2.5, '--x must be an integer, got 2.5'),
    ('mode', 'fast', '--x must be one of realtime, lockstep'),
    ('record', 'yes', '--x must be true or false'),
    ('speed_kmh', True, '--x must be a number, got True'),
])
def test_check_value_names_the_option(name, value, message):
    with pytest.raises(ConfigError, match=message):
        check_value(name, value, '--x')


def test_plan_refuses_a_broken_model_file_before_writing(tmp_path):
    text = (ROOT / 'config' / 'pantographs' / 'en50318_reference.yaml').read_text()
    assert '  masses: [' in text
    bad = tmp_path / 'negative_mass.yaml'
    bad.write_text(text.replace('  masses: [', '  masses: [-1.0, ', 1))
    cfg = RunConfig(pantograph=str(bad), duration=1.0, bag=str(tmp_path / 'b'))
    with pytest.raises(ConfigError, match=r"negative_mass.yaml: parameters: 'masses\[0\]' "
                       'must be > 0'):
        plan_run(cfg, tmp_path / 'p', line_length=600.0)
    assert not (tmp_path / 'p').exists() and not (tmp_path / 'b').exists()


def test_plan_validates_every_node_parameter_before_start(tmp_path):
    cfg = RunConfig(duration=1.0, bag=str(tmp_path / 'b'), record=False,
                    params={'quality_monitor': {'window_length': -3.0},
                            'catenary': {'nonsense': 1}})
    with pytest.raises(ConfigError) as err:
        plan_run(cfg, tmp_path / 'p', line_length=600.0)
    text = str(err.value)
    assert "quality_monitor: parameter 'window_length': -3.0 is out of range" in text
    assert "catenary: unknown parameter 'nonsense'" in text
    assert not (tmp_path / 'p').exists()
    # A value the run config allows but a node does not: caught as well.
    cfg = RunConfig(duration=1.0, record=False, bag=str(tmp_path / 'b'),
                    params={'pantograph_sim': {'watchdog_s': 1e-4}})
    with pytest.raises(ConfigError, match="pantograph_sim: parameter 'watchdog_s'"):
        plan_run(cfg, tmp_path / 'p', line_length=600.0)


def test_discovery_is_this_host_only_unless_network(tmp_path, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '42')
    env, text = discovery_env(False, {'ROS_DOMAIN_ID': '42',
                                      'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                                      'ROS_STATIC_PEERS': '10.0.0.2'})
    assert env == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': ''}
    assert text.startswith('discovery: this host only') and 'ROS_DOMAIN_ID=42' in text
    env, text = discovery_env(True, {'ROS_STATIC_PEERS': '10.0.0.2'})
    assert env == {}
    assert 'network (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (the default)' in text
    assert 'ROS_STATIC_PEERS=10.0.0.2' in text and 'ROS_DOMAIN_ID=0' in text
    plan = plan_run(RunConfig(duration=1.0, record=False, bag=str(tmp_path / 'b')),
                    tmp_path / 'p', line_length=600.0)
    assert all(n.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' for n in plan.nodes)
    assert plan.discovery.startswith('discovery: this host only')
    plan = plan_run(RunConfig(duration=1.0, record=False, bag=str(tmp_path / 'b'),
                              network=True), tmp_path / 'p', line_length=600.0)
    assert all('ROS_AUTOMATIC_DISCOVERY_RANGE' not in n.env for n in plan.nodes)
    assert plan.discovery.startswith('discovery: network')


def test_launch_arguments_plan_what_panto_run_plans(tmp_path):
    values = {name: '' for name in run_config.LAUNCH_ARGUMENTS}
    values.update(mode='lockstep', duration='2', bag=str(tmp_path / 'b'), record='false')
    plan = plan_from_launch_arguments(values, tmp_path / 'l')
    same = plan_run(RunConfig(mode='lockstep', duration=2.0, bag=str(tmp_path / 'b'),
                              record=False), tmp_path / 'r')
    def params(p):  # each plan has a run id of its own
        return [(n.name, {k: v for k, v in n.parameters.items() if k != 'run_id'}, n.env)
                for n in p.nodes]
    assert params(plan) == params(same)
    for bad, message in ((dict(speed_kmh='nan'), 'launch argument speed_kmh:=nan must be '
                          'a finite number'),
                         (dict(rate_hz='fast'), 'launch argument rate_hz:=fast must be a '
                          'number'),
                         (dict(record='maybe'), 'launch argument record:=maybe must be true '
                          'or false')):
        with pytest.raises(ConfigError, match=message):
            plan_from_launch_arguments({**values, **bad}, tmp_path / 'x')


def _fake_plan(tmp_path, monkeypatch, sim_body):
    """Return a plan of two plain scripts named like the nodes (no ROS)."""
    monkeypatch.setenv('PYTHONPATH', str(tmp_path))
    sleeper = ('import signal, sys, time\n'
               'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n'
               'print("up", flush=True)\n'
               'while True: time.sleep(0.02)\n')
    specs = [_script(tmp_path, 'catenary', sleeper), _script(tmp_path, 'pantograph_sim',
                                                              sim_body)]
    for s in specs:
        s.argv = (lambda m=s.module: [sys.executable, '-m', m])
    return RunPlan(nodes=specs, bag=tmp_path / 'bag', steps=1, duration=1.0,
                   mode='lockstep', line_length=600.0,
                   report_path=tmp_path / 'bag' / 'quality_report.json',
                   loop_report_path=tmp_path / 'bag' / 'loop_report.json', record=False)


def test_run_outcome_finished(tmp_path, monkeypatch):
    plan = _fake_plan(tmp_path, monkeypatch, 'print("done", flush=True)\n')
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'loop_report.json').write_text('{"steps": 1}')
    lines, logs = [], []
    out = run_outcome.run(plan, timeout=60, echo=lines.append, log=logs.append)
    assert out.outcome is Outcome.FINISHED and out.exit_code == 0 and out.ok
    assert out.node == 'pantograph_sim' and out.codes == {'catenary': 0, 'pantograph_sim': 0}
    assert out.loop_report == {'steps': 1} and out.report is None and out.bag is None
    assert out.messages == [] and logs == [] and '[pantograph_sim] done' in lines


def test_run_outcome_died(tmp_path, monkeypatch):
    plan = _fake_plan(tmp_path, monkeypatch, 'import sys; print("bad", flush=True); '
                      'sys.exit(2)\n')
    logs = []
    out = run_outcome.run(plan, timeout=60, echo=None, log=logs.append)
    assert out.outcome is Outcome.DIED and out.exit_code == 1 and not out.ok
    assert out.node == 'pantograph_sim' and out.codes['pantograph_sim'] == 2
    assert out.messages == ["node 'pantograph_sim' died (exit code 2 (configuration "
                            "error)); stopped the others"]
    assert logs == ['panto run: ' + out.messages[0]] and out.tails['pantograph_sim'] == ['bad']


def test_run_outcome_missing_bag_fails(tmp_path, monkeypatch):
    plan = _fake_plan(tmp_path, monkeypatch, 'pass\n')
    plan.record = True
    out = run_outcome.run(plan, timeout=60, echo=None, log=None)
    assert out.outcome is Outcome.FINISHED and out.exit_code == 1
    assert out.messages == [f'the recorder left no bag at {tmp_path / "bag"}']


@pytest.mark.parametrize('how, code', [('event', EXIT_SIGINT), (signal.SIGINT, EXIT_SIGINT),
                                       (signal.SIGTERM, EXIT_SIGTERM)])
def test_run_outcome_interrupted(tmp_path, monkeypatch, how, code):
    import threading
    forever = 'import time\nprint("up", flush=True)\nwhile True: time.sleep(0.02)\n'
    plan = _fake_plan(tmp_path, monkeypatch, forever)
    stop = Event()

    def interrupt(lnch):
        def fire():
            wait = 0
            while not all(p.tail for p in lnch.procs.values()) and wait < 300:
                wait += 1
                stop.wait(0.05)
            if how == 'event':
                stop.set()
            else:
                os.kill(os.getpid(), how)
        threading.Thread(target=fire, daemon=True).start()
    out = run_outcome.run(plan, timeout=60, echo=None, log=None, stop=stop, on_start=interrupt)
    assert out.outcome is Outcome.INTERRUPTED and out.exit_code == code
    assert out.signal == (None if how == 'event' else how)
    # Stopped in order with SIGINT: the simulation script has no handler for it.
    assert out.codes == {'catenary': 0, 'pantograph_sim': -signal.SIGINT}
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored


def test_start_runs_in_the_background_until_stopped(tmp_path, monkeypatch):
    forever = 'import time\nprint("up", flush=True)\nwhile True: time.sleep(0.02)\n'
    plan = _fake_plan(tmp_path, monkeypatch, forever)
    handle = run_outcome.start(plan, timeout=60, echo=None, log=None)
    try:
        assert sorted(handle.procs) == ['catenary', 'pantograph_sim']
        assert not handle.done()
        assert all(p.returncode is None for p in handle.procs.values())
        with pytest.raises(TimeoutError):
            handle.wait(timeout=0.2)
        out = handle.stop(timeout=60)
    finally:
        for p in handle.procs.values():
            p.signal(signal.SIGKILL)
    assert handle.done() and out.outcome is Outcome.INTERRUPTED
    assert out.exit_code == EXIT_SIGINT and out.signal is None
    assert out.codes == {'catenary': 0, 'pantograph_sim': -signal.SIGINT}


def test_an_interrupt_wins_over_the_nodes_it_ended(tmp_path, monkeypatch):
    # SIGTERM to the whole process group ends the nodes too: that is an interrupt.
    monkeypatch.setenv('PYTHONPATH', str(tmp_path))
    spec = _script(tmp_path, 'crashy', 'import sys; sys.exit(3)')
    spec.argv = lambda: [sys.executable, '-m', 'crashy']
    lnch = Launcher([spec], echo=None)
    lnch.start()
    lnch.procs['crashy'].proc.wait(30)
    assert lnch.wait('other', timeout=5, interrupted=Event()) == (Outcome.DIED, 'crashy', 3)
    stop = Event()
    stop.set()
    assert lnch.wait('other', timeout=5, interrupted=stop) == (Outcome.INTERRUPTED, None, None)


def test_run_outcome_timeout(tmp_path, monkeypatch):
    forever = 'import time\nprint("up", flush=True)\nwhile True: time.sleep(0.02)\n'
    plan = _fake_plan(tmp_path, monkeypatch, forever)
    out = run_outcome.run(plan, timeout=0.5, echo=None, log=None, stop_timeout=5)
    assert out.outcome is Outcome.TIMEOUT and out.exit_code == 1
    assert out.messages[0] == 'the run did not finish within 0.5 s wall time; stopped the nodes'
    assert out.outcome == 'timeout'  # an Outcome is also its string (older callers)


def test_realtime_listeners_run_below_the_loop_above_normal_processes(tmp_path):
    for mode, want in (('realtime', '5'), ('lockstep', None)):
        cfg = RunConfig(mode=mode, duration=1.0, bag=str(tmp_path / mode),
                        realtime_priority=10)
        plan = plan_run(cfg, tmp_path / f'p_{mode}', line_length=600.0)
        env = {s.name: s.env.get('PANTO_RT_PRIORITY') for s in plan.nodes}
        assert env['quality_monitor'] == want and env['recorder'] == want, mode
        assert env['catenary'] == ('10' if mode == 'realtime' else None)


def test_beside_a_rig_the_listeners_run_at_normal_scheduling(tmp_path):
    # The rig's loop alone comes near the kernel's RT throttling on 2 cores: the
    # listeners leave it the SCHED_FIFO budget (plan._node_env says what was measured).
    cfg = RunConfig(mode='realtime', duration=1.0, bag=str(tmp_path / 'b'), rig='virtual',
                    realtime_priority=10)
    plan = plan_run(cfg, tmp_path / 'p', line_length=600.0)
    env = {s.name: s.env.get('PANTO_RT_PRIORITY') for s in plan.nodes}
    assert env['quality_monitor'] is None and env['recorder'] is None, env
    assert env['rig_bridge'] == env['virtual_rig'] == env['catenary'] == '10', env


def test_realtime_on_this_host_gives_every_node_the_shared_memory_profile(tmp_path,
                                                                          monkeypatch):
    import xml.etree.ElementTree as ET
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
    paths = {}
    for mode, network, want in (('realtime', False, True), ('realtime', True, False),
                                ('lockstep', False, False)):
        cfg = RunConfig(mode=mode, duration=1.0, bag=str(tmp_path / f'{mode}{network}'),
                        network=network)
        plan = plan_run(cfg, tmp_path / f'p_{mode}{network}', line_length=600.0)
        files = {s.env.get('FASTRTPS_DEFAULT_PROFILES_FILE') for s in plan.nodes}
        assert len(files) == 1, files  # every node, or none
        paths[mode, network] = files.pop()
        assert (paths[mode, network] is not None) == want, (mode, network, paths)
    # The file is a Fast DDS profile: a shared-memory transport, 4 MB, 4096 samples.
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(paths['realtime', False]).getroot()
    shm = root.find('.//p:transport_descriptor', ns)
    assert shm.find('p:type', ns).text == 'SHM'
    assert int(shm.find('p:segment_size', ns).text) == 4 * 1024 * 1024
    assert int(shm.find('p:port_queue_capacity', ns).text) == 4096
    # A profile the user set is theirs: panto run keeps it.
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/etc/mine.xml')
    plan = plan_run(RunConfig(duration=1.0, bag=str(tmp_path / 'mine')), tmp_path / 'pm',
                    line_length=600.0)
    assert all('FASTRTPS_DEFAULT_PROFILES_FILE' not in s.env for s in plan.nodes)


def test_the_reports_of_two_pantographs_judge_the_run_on_both(tmp_path):
    """The trailing pantograph decides too, and its recorded losses are counted.

    The figures at the top stay pantograph 1's (as a one-pantograph run's); the verdict
    is the run's. pantograph 2 passes its own checks here but lost 5 samples in the bag.
    """
    import json
    bag = tmp_path / 'bag'
    bag.mkdir()
    checks = [{'passed': True, 'description': 'x', 'value': 1.0}]
    for i, (v, ok) in enumerate((('passed', True), ('failed', False)), start=1):
        (bag / f'quality_report_{i}.json').write_text(json.dumps(
            {'verdict': v, 'passed': v == 'passed', 'degraded': False, 'reasons': [],
             'checks_passed': ok, 'whole': {'fm': 100.0 + i},
             'evaluation': {'checks': checks, 'samples': 10}}))
        (bag / f'loop_report_{i}.json').write_text(json.dumps(
            {'steps': 100, 'retransmits': 0, 'final': True}))
    topics = [{'topic_metadata': {'name': '/pantograph_1/contact_force'},
               'message_count': 101},
              {'topic_metadata': {'name': '/pantograph_2/contact_force'},
               'message_count': 96}]
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'topics_with_message_count': topics}}))
    plan = RunPlan(nodes=[], bag=bag, steps=100, duration=0.1, mode='lockstep',
                   line_length=600.0, report_path=bag / 'quality_report.json',
                   loop_report_path=bag / 'loop_report.json', pantographs=2,
                   spacing=200.0)
    run_outcome.combine_reports(plan)
    rep = json.loads(plan.report_path.read_text())
    assert rep['whole'] == {'fm': 101.0}  # pantograph 1's figures
    assert rep['verdict'] == 'failed' and rep['passed'] is False  # pantograph 2 failed
    assert [p['verdict'] for p in rep['pantographs']] == ['passed', 'failed']
    said = []
    loop = json.loads(plan.loop_report_path.read_text())
    report, degraded = run_outcome._judge(plan, rep, loop, said.append)
    assert degraded and report['verdict'] == 'degraded' and report['passed'] is False
    assert report['reasons'] == ['recorder: 5 of 101 pantograph_2/contact_force samples lost '
                                 '(no reader counts for it in metadata.yaml): the bag is not '
                                 'complete']
    assert report['bag']['complete'] is False
    assert report['bag']['missing']['/pantograph_2/contact_force']['samples'] == 5
    assert json.loads(plan.report_path.read_text())['verdict'] == 'degraded'


def test_rt_throttling_is_read_and_named_in_a_realtime_rig_plan(tmp_path, monkeypatch):
    runtime, period = tmp_path / 'runtime', tmp_path / 'period'
    period.write_text('1000000\n')
    for text, want in (('950000\n', (950000, 1000000)), ('-1\n', None),
                       ('1000000\n', None), ('garbage\n', None)):
        runtime.write_text(text)
        assert run_plan.rt_throttling(runtime, period) == want, text
    assert run_plan.rt_throttling(tmp_path / 'missing', period) is None
    note = run_plan.rt_throttling_note((950000, 1000000))
    assert 'more than 95% of a CPU' in note and 'up to 50 ms' in note, note
    assert 'sysctl kernel.sched_rt_runtime_us=-1' in note
    assert run_plan.rt_throttling_note(None) is None
    # In the plan of a realtime rig run, not of a lockstep one.
    monkeypatch.setattr(run_plan, 'rt_throttling', lambda: (950000, 1000000))
    for mode, said in (('realtime', True), ('lockstep', False)):
        plan = plan_run(RunConfig(rig='virtual', mode=mode, duration=1.0,
                                  bag=str(tmp_path / f'b_{mode}')), tmp_path / f'p_{mode}')
        assert any('kernel RT throttling is on' in n for n in plan.notes) == said, plan.notes
    monkeypatch.setattr(run_plan, 'rt_throttling', lambda: None)
    plan = plan_run(RunConfig(rig='virtual', mode='realtime', duration=1.0,
                              bag=str(tmp_path / 'b_off')), tmp_path / 'p_off')
    assert not any('RT throttling' in n for n in plan.notes)
