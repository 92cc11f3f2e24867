"""The shipped launch file, run by the real launch and launch_ros (full ROS installs).

launch and launch_ros are not on PyPI: these tests skip, saying why, on a machine that
has only the PyPI wheels. With them installed (the jazzy sources, ``pip install
--no-deps``; PLATFORM.md), the launch file is run by ``launch.LaunchService`` in a child
process, as ``ros2 launch panto_ros panto_ros.launch.py`` runs it, on the source tree.
"""

import importlib.util
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import pytest
import yaml

from panto_ros.run.config import RunConfig
from panto_ros.run.plan import plan_run

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'panto_ros.launch.py'

# What `ros2 launch` does with a launch file and `name:=value` arguments.
RUNNER = """
import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
args = [tuple(a.split(':=', 1)) for a in sys.argv[2:]]
service = LaunchService()
service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]), launch_arguments=args)]))
sys.exit(service.run())
"""


def _missing() -> str | None:
    for module in ('launch', 'launch_ros', 'ament_index_python'):
        spec = importlib.util.find_spec(module)
        # This repository's launch/ folder is a namespace package "launch": not the library.
        if spec is None or spec.origin is None:
            return (f'{module} is not installed (not on PyPI; install the jazzy sources '
                    'of ros2/launch and ros2/launch_ros with pip --no-deps)')
    exe = Path(sys.prefix) / 'lib' / 'panto_ros' / 'pantograph_sim'
    if not exe.is_file():
        return f'no {exe}: launch_ros runs the installed executables (pip install .)'
    return None


pytestmark = pytest.mark.skipif(_missing() is not None, reason=_missing() or '')


class Launch:
    """The launch file running in a child process; its output lines collected."""

    def __init__(self, log_dir: Path, *args: str, env: dict | None = None):
        env = dict(os.environ, **(env or {}))
        env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
        paths = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *paths])
        env['ROS_LOG_DIR'] = str(log_dir)
        self.proc = subprocess.Popen(
            [sys.executable, '-c', RUNNER, str(LAUNCH_FILE), *args], env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def text(self) -> str:
        return '\n'.join(self.lines)

    def wait_for(self, text: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hit = next((ln for ln in self.lines if text in ln), None)
            if hit is not None:
                return hit
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f'no {text!r} in the launch output:\n{self.text()}')

    def finish(self, timeout: float) -> int:
        try:
            code = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        self._reader.join(5)
        return code


@pytest.fixture
def launch_domain(monkeypatch):
    from .nodes.conftest import next_domain
    monkeypatch.setenv('ROS_DOMAIN_ID', str(next_domain()))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def _bag_counts(bag: Path) -> dict:
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count']}


def test_launch_file_runs_the_plan_of_panto_run(launch_domain, tmp_path):
    bag = tmp_path / 'bag'
    # Discovery OFF in the caller's environment: the loop closes only if the launch file
    # gives its nodes LOCALHOST, as panto run does (and no packet can leave the host).
    run = Launch(tmp_path / 'log', 'mode:=lockstep', 'duration:=1.0', f'bag:={bag}',
                 env={'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'})
    try:
        code = run.finish(timeout=180)
    finally:
        text = run.text()
    assert code == 0, text
    for node in ('recorder', 'quality_monitor', 'catenary', 'pantograph_sim'):
        assert any(f'[INFO] [{node}-' in ln and 'process has finished cleanly' in ln
                   for ln in run.lines), (node, text)
    assert 'expecting type' not in text and 'Traceback' not in text, text
    # The start conditions are plan_run's (the same source as panto run).
    plan = plan_run(RunConfig(mode='lockstep', duration=1.0, bag=str(tmp_path / 'x')),
                    tmp_path / 'params')
    wait = ', '.join(plan.node('pantograph_sim').parameters['wait_for'])
    assert wait == 'contact_force>=3, panhead/state>=1, /clock>=1, /line/geometry>=2'
    assert f'waiting for {wait}' in text
    assert 'discovery: this host only' in text
    # panto run's stop order: the catenary only after the simulation finished.
    finished = run.wait_for('[pantograph_sim-4]: process has finished cleanly', 1)
    stop_cat = run.wait_for("sending signal 'SIGINT' to process[catenary", 1)
    assert run.lines.index(finished) < run.lines.index(stop_cat)
    counts = _bag_counts(bag)
    assert counts['/contact_force'] == 1001 and counts['/wire/excitation'] == 1001
    assert counts['/train/odometry'] == 1000 and counts['/clock'] == 1001
    report = yaml.safe_load((bag / 'quality_report.json').read_text())
    assert report['whole']['samples'] == 1000
    assert 'current-collection quality' in text  # printed at the end, as panto run does


def test_launch_file_runs_two_pantographs(launch_domain, tmp_path):
    # The plan's namespaces, executables, finishers and stop order reach launch_ros.
    bag = tmp_path / 'bag'
    run = Launch(tmp_path / 'log', 'mode:=lockstep', 'duration:=0.5', 'pantographs:=2',
                 'spacing:=100', f'bag:={bag}')
    try:
        code = run.finish(timeout=240)
    finally:
        text = run.text()
    assert code == 0, text
    assert 'Traceback' not in text, text
    counts = _bag_counts(bag)
    for i in (1, 2):
        assert counts[f'/pantograph_{i}/contact_force'] == 501, (i, counts)
        assert counts[f'/pantograph_{i}/wire/excitation'] == 501, (i, counts)
    report = yaml.safe_load((bag / 'quality_report.json').read_text())
    assert [p['whole']['samples'] for p in report['pantographs']] == [500, 500], report


def test_launch_file_without_the_simulated_pantograph(launch_domain, tmp_path):
    bag = tmp_path / 'bag'
    run = Launch(tmp_path / 'log', 'sim:=false', 'mode:=lockstep', f'bag:={bag}')
    try:
        run.wait_for('[catenary]: lockstep: line', 120)
        run.wait_for('recording all topics into', 60)
        run.wait_for('[quality_monitor]: monitoring contact_force', 60)
        assert not any('pantograph_sim' in ln and 'process started' in ln
                       for ln in run.lines), run.text()
        os.killpg(run.proc.pid, signal.SIGINT)  # Ctrl-C in the terminal
        code = run.finish(timeout=60)
    finally:
        if run.proc.poll() is None:
            os.killpg(run.proc.pid, signal.SIGKILL)
    text = run.text()
    assert code == 0, text
    for node in ('recorder', 'quality_monitor', 'catenary'):
        assert any(f'[{node}-' in ln and 'process has finished cleanly' in ln
                   for ln in run.lines), (node, text)
    assert (bag / 'metadata.yaml').is_file()
    assert (bag / 'quality_report.json').is_file()


def test_launch_file_refuses_a_bad_argument_before_any_node_starts(launch_domain, tmp_path):
    bag = tmp_path / 'bag'
    run = Launch(tmp_path / 'log', 'speed_kmh:=5000', f'bag:={bag}')
    code = run.finish(timeout=120)
    text = run.text()
    assert code != 0, text
    assert 'launch argument speed_kmh:=5000 must be in (0, 600]' in text
    assert 'process started' not in text
    assert not bag.exists()
