"""``panto run`` as a user runs it: option errors, exit codes, signals, discovery range.

Configuration errors must be found before any node starts (exit 2, a message naming
the option or the file and key, nothing written, no traceback); SIGTERM exits 143 and
Ctrl-C 130, with the bag closed; the nodes discover on this host only unless
``--network``, and the run says which.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import pytest

from panto_ros.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def run_domain(monkeypatch):
    """Give the test domain base + 17 of its block, discovery on this host."""
    base = int(os.environ.get('PANTO_TEST_DOMAIN_BASE', '0'))
    domain = base + 17 if base else 1 + os.getpid() % 100
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain


@pytest.mark.parametrize('args, message', [
    (['--speed', 'nan'], '--speed must be a finite number, got nan'),
    (['--speed', '5000'], '--speed must be in (0, 600], got 5000'),
    (['--speed', '0'], '--speed must be in (0, 600], got 0'),
    (['--rate', '0'], '--rate must be in [10, 20000], got 0'),
    (['--rate', '-5'], '--rate must be in [10, 20000], got -5'),
    (['--rate', 'inf'], '--rate must be a finite number, got inf'),
    (['--duration', 'nan'], '--duration must be a finite number, got nan'),
    (['--duration', '-1'], '--duration must be in (0, 1e+06], got -1'),
    (['--start-timeout', '0'], '--start-timeout must be in (0, 3600], got 0'),
    (['--timeout', 'nan'], '--timeout must be a finite number > 0, got nan'),
    (['--pantographs', '0'], '--pantographs must be in [1, 8], got 0'),
    (['--pantographs', '2', '--spacing', '0.5'], '--spacing must be in [1, 10000], got 0.5'),
    (['--pantograph', 'no_such_model'], "no pantograph config named 'no_such_model'"),
])
def test_bad_option_exits_2_naming_it_and_writes_nothing(tmp_path, monkeypatch, capsys,
                                                         args, message):
    monkeypatch.chdir(tmp_path)
    bag = tmp_path / 'bag'
    assert main(['run', *args, '--bag', str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('panto run: configuration error: ') and message in err, err
    assert list(tmp_path.iterdir()) == []  # no bag folder, nothing else either


def _model_with(tmp_path, old, new):
    text = (ROOT / 'config' / 'pantographs' / 'en50318_reference.yaml').read_text()
    assert old in text
    path = tmp_path / 'models' / 'broken.yaml'
    path.parent.mkdir()
    path.write_text(text.replace(old, new, 1))
    return path


def test_model_file_error_exits_2_before_any_node(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    model = _model_with(tmp_path, '  masses: [', '  masses: [-1.0, ')
    assert main(['run', '--pantograph', str(model), '--bag', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err
    assert f"{model}: parameters: 'masses[0]' must be > 0, got -1.0" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['models']


def test_node_parameter_range_exits_2_before_any_node(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / 'run.yaml'
    cfg.write_text('params:\n  quality_monitor: {window_length: -5.0}\n'
                   '  pantograph_sim: {command_limit: 200000.0}\n')
    assert main(['run', '--config', str(cfg), '--bag', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err
    assert "quality_monitor: parameter 'window_length': -5.0 is out of range" in err, err
    assert "pantograph_sim: parameter 'command_limit': 200000.0 is out of range" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['run.yaml']


def test_configuration_error_has_no_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT),
                                                       os.environ.get('PYTHONPATH', '')]))
    r = subprocess.run([sys.executable, '-m', 'panto_ros.cli', 'run', '--speed', 'nan',
                        '--bag', str(tmp_path / 'bag')], env=env, capture_output=True,
                       text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and 'Traceback' not in r.stderr + r.stdout, r.stderr
    assert r.stderr == 'panto run: configuration error: --speed must be a finite number, ' \
        'got nan\n'
    assert not (tmp_path / 'bag').exists()


class Run:
    """``panto run`` in a child process; its output lines collected."""

    def __init__(self, *args, env=None, cwd=None):
        e = dict(os.environ if env is None else env)
        e['PYTHONPATH'] = os.pathsep.join([str(ROOT), e.get('PYTHONPATH', '')])
        self.proc = subprocess.Popen([sys.executable, '-m', 'panto_ros.cli', 'run', *args],
                                     env=e, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, cwd=cwd)
        self.lines = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def text(self):
        return '\n'.join(self.lines)

    def wait_for(self, text, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hit = next((ln for ln in self.lines if text in ln), None)
            if hit is not None:
                return hit
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f'no {text!r} in the output:\n{self.text()}')

    def finish(self, timeout):
        try:
            return self.proc.wait(timeout)
        finally:
            self.proc.kill()
            self._reader.join(5)


def _children(pid):
    out = {}
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
            if int(fields[1]) == pid:
                cmd = (stat.parent / 'cmdline').read_bytes().split(b'\0')
                env = (stat.parent / 'environ').read_bytes().split(b'\0')
                out[b' '.join(cmd).decode()] = dict(
                    e.decode().split('=', 1) for e in env if b'=' in e)
        except (OSError, IndexError, ValueError):
            pass
    return out


@pytest.mark.parametrize('sig, code', [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_exit_codes_and_localhost_discovery(run_domain, tmp_path, sig, code):
    # The caller's environment turns discovery OFF: the loop can only close if panto run
    # gives its nodes LOCALHOST itself (and no DDS packet can leave this machine).
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='OFF', ROS_STATIC_PEERS='')
    bag = tmp_path / 'bag'
    run = Run('--mode', 'realtime', '--duration', '8', '--bag', str(bag), env=env,
              cwd=tmp_path)
    try:
        line = run.wait_for('panto run: discovery:', 60)
        assert line == ('panto run: discovery: this host only (ROS_AUTOMATIC_DISCOVERY_RANGE'
                        f'=LOCALHOST, ROS_DOMAIN_ID={run_domain}); --network (network:=true) '
                        'to reach other hosts')
        run.wait_for('loop closed', 90)
        run.wait_for('recording /contact_force', 30)
        nodes = _children(run.proc.pid)
        assert len(nodes) == 4, nodes
        for cmd, node_env in nodes.items():
            assert node_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST', cmd
            assert node_env['ROS_STATIC_PEERS'] == '', cmd
        run.proc.send_signal(sig)
        assert run.finish(60) == code, run.text()
    finally:
        run.proc.kill()
    name = signal.Signals(sig).name
    assert f'panto run: interrupted ({name}); nodes stopped' in run.text()
    assert (bag / 'metadata.yaml').is_file() and (bag / 'quality_report.json').is_file()


def test_network_option_leaves_discovery_to_the_environment(run_domain, tmp_path):
    # The environment keeps LOCALHOST, so this test sends nothing off the machine either.
    bag = tmp_path / 'bag'
    run = Run('--network', '--mode', 'lockstep', '--duration', '0.2', '--no-record',
              '--bag', str(bag), '--quiet', cwd=tmp_path)
    assert run.finish(120) == 0, run.text()
    assert ('panto run: discovery: network (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, '
            f'ROS_DOMAIN_ID={run_domain}); any host that reaches this domain can publish '
            'commands and set parameters') in run.lines, run.text()
    assert (bag / 'quality_report.json').is_file()
