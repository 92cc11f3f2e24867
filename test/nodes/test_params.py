"""Parameters: the tables, the pure validator, start refusals and run-time refusals."""

import os
import signal
import subprocess
import sys

import pytest

from panto_ros.nodes import params

from .conftest import ROOT, wait_until


@pytest.mark.parametrize('node, args, message', [
    ('pantograph_sim', ['-p', 'rate_hz:=5.0'], 'rate_hz'),
    ('pantograph_sim', ['-p', 'pantograph:=no_such_pantograph'], 'no_such_pantograph'),
    ('pantograph_sim', ['-p', 'watchdog_action:=panic'], 'watchdog_action'),
    ('catenary', ['-p', 'catenary:=no_such_line'], 'no_such_line'),
    ('catenary', ['-p', 'start_position:=1000.0'], 'beyond the end of the line'),
    ('quality_monitor', ['-p', 'limit_profile:=en12345'], 'limit_profile'),
])
def test_bad_start_parameters(domain, node, args, message):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, '-m', f'panto_ros.nodes.{node}', '--ros-args',
                        '--params-file', str(ROOT / 'config' / 'params' / f'{node}.yaml'),
                        *args], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert message in r.stderr and 'Traceback' not in r.stderr, r.stderr


# --- the parameter tables -------------------------------------------------------------

def test_pure_validator_names_node_parameter_and_range():
    import sys
    errors = params.validate('pantograph_sim', {
        'speed_kmh': 700.0, 'watchdog_action': 'panic', 'rate_hz': 1000,
        'wait_for': ['contact_force>=x'], 'no_such': 1.0})
    assert errors == [
        "pantograph_sim: parameter 'speed_kmh': 700.0 is out of range: a double in "
        '[0, 600]',
        "pantograph_sim: parameter 'watchdog_action': 'panic' is not one of hold, "
        'zero_command',
        "pantograph_sim: parameter 'rate_hz': expects a double in [10, 20000], got int 1000",
        "pantograph_sim: parameter 'wait_for': wait_for entry 'contact_force>=x': 'x' is "
        'not an integer',
        "pantograph_sim: unknown parameter 'no_such'; known: " + ', '.join(
            params.PANTOGRAPH_SIM.names)]
    # Across parameters: a watchdog shorter than one tick.
    assert params.validate('pantograph_sim', {'rate_hz': 100.0, 'watchdog_s': 0.005}) == [
        'pantograph_sim: watchdog_s=0.005 is shorter than one tick (1/rate_hz = 0.01 s)']
    assert params.validate('catenary', {'speed_kmh': 250.0, 'use_sim_time': True}) == []
    with pytest.raises(params.ConfigError, match="catenary: parameter 'speed_kmh'"):
        params.check('catenary', {'speed_kmh': -1.0})
    with pytest.raises(params.ConfigError, match='unknown node'):
        params.validate('no_node', {})
    # Pure data: the tables and the validator need no rclpy (checked in a clean process).
    code = ('import sys; from panto_ros.nodes import params; '
            "params.validate('recorder', {'bag': 'x'}); sys.exit('rclpy' in sys.modules)")
    assert subprocess.run([sys.executable, '-c', code], env=dict(
        os.environ, PYTHONPATH=str(ROOT))).returncode == 0


def test_one_speed_range_and_safety_parameters_read_only():
    sim, cat = params.PANTOGRAPH_SIM, params.CATENARY
    assert sim['speed_kmh'].range == cat['speed_kmh'].range == params.SPEED_KMH_RANGE
    assert params.validate('catenary', {'speed_kmh': 650.0})
    assert params.validate('pantograph_sim', {'speed_kmh': 650.0})
    for name in ('command_limit', 'watchdog_s', 'watchdog_action', 'max_lag_ticks'):
        assert sim[name].read_only, name
    settable = {t.node: {p.name for p in t.rows if not p.read_only}
                for t in params.TABLES.values()}
    assert settable == {
        'pantograph_sim': {'retry_s', 'handshake_retry_s', 'diagnostics_period_s'},
        'catenary': {'diagnostics_period_s'},
        'quality_monitor': {'limit_profile', 'diagnostics_period_s', 'print_report'},
        'recorder': {'discovery_period_s', 'poll_period_s', 'diagnostics_period_s'},
        'rig_bridge': set(),
        'virtual_rig': set()}
    for table in params.TABLES.values():
        assert list(table.config.__dataclass_fields__) == list(table.names)
        assert params.validate(table, table.defaults()) == [], table.node


def test_shipped_and_generated_parameters_pass_the_tables(tmp_path):
    import yaml

    from panto_ros.run.config import RunConfig
    from panto_ros.run.plan import plan_run
    for node in params.TABLES:
        shipped = yaml.safe_load((ROOT / 'config' / 'params' / f'{node}.yaml').read_text())
        assert params.validate(node, shipped[node]['ros__parameters']) == [], node
    for mode in ('realtime', 'lockstep'):
        plan = plan_run(RunConfig(mode=mode, duration=2.0, bag=str(tmp_path / mode)),
                        tmp_path / f'params_{mode}')
        for spec in plan.nodes:
            assert params.validate(spec.name, spec.parameters) == [], (mode, spec.name)


def _call(probe, node, srv_type, name, request):
    client = probe.node.create_client(srv_type, f'/{node}/{name}')
    assert client.wait_for_service(timeout_sec=20), f'/{node}/{name}'
    future = client.call_async(request)
    wait_until(future.done, 10, f'{name} on {node}')
    return future.result()


def test_read_only_parameters_refused_over_dds(probe):
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
    from rclpy.parameter import Parameter
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, '-m', f'panto_ros.nodes.{node}', '--ros-args',
                               '--params-file',
                               str(ROOT / 'config' / 'params' / f'{node}.yaml')],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for node in ('pantograph_sim', 'catenary')]
    try:
        def set_(node, **values):
            req = SetParameters.Request(parameters=[
                Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
            return _call(probe, node, SetParameters, 'set_parameters', req).results[0]

        for name, value in (('command_limit', 20.0), ('watchdog_s', 1.0),
                            ('watchdog_action', 'hold'), ('max_lag_ticks', 5)):
            r = set_('pantograph_sim', **{name: value})
            assert not r.successful, name
            assert r.reason == f'Trying to set a read-only parameter: {name}.'
        got = _call(probe, 'pantograph_sim', GetParameters, 'get_parameters',
                    GetParameters.Request(names=['command_limit', 'watchdog_action']))
        assert [got.values[0].double_value, got.values[1].string_value] == [
            1000.0, 'zero_command']
        r = set_('pantograph_sim', retry_s=0.25)
        assert r.successful, r.reason
        r = set_('pantograph_sim', retry_s=100.0)
        assert not r.successful and 'retry_s' in r.reason and 'out of range' in r.reason
        r = set_('catenary', speed_kmh=100.0)
        assert not r.successful and 'read-only' in r.reason
        # One speed range on both nodes, as their descriptors tell `ros2 param describe`.
        ranges = []
        for node in ('pantograph_sim', 'catenary'):
            d = _call(probe, node, DescribeParameters, 'describe_parameters',
                      DescribeParameters.Request(names=['speed_kmh'])).descriptors[0]
            assert d.read_only
            ranges.append((d.floating_point_range[0].from_value,
                           d.floating_point_range[0].to_value))
        assert ranges == [params.SPEED_KMH_RANGE] * 2
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
