"""The package installs as ament_python wants it, with pip and with colcon."""

import ast
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
import zipfile

import pytest

ROOT = Path(__file__).resolve().parent.parent


def node_modules() -> list[str]:
    """Return the modules of panto_ros/nodes with a top-level main() (each a node)."""
    out = []
    for path in sorted((ROOT / 'panto_ros' / 'nodes').glob('*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'))
        if any(isinstance(n, ast.FunctionDef) and n.name == 'main' for n in tree.body):
            out.append(path.stem)
    return out


NODES = node_modules()
#: What ``ros2 pkg executables panto_ros`` must list: every node (README, "Putting a
#: real rig in the loop", starts rig_bridge and virtual_rig with ros2 run).
EXECUTABLES = ('catenary', 'pantograph_sim', 'quality_monitor', 'recorder', 'rig_bridge',
               'virtual_rig')


def test_every_node_is_an_executable():
    # setup.py's NODES (console scripts, wheel wrappers) against the node modules.
    tree = ast.parse((ROOT / 'setup.py').read_text(encoding='utf-8'))
    table = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and any(getattr(t, 'id', '') == 'NODES' for t in n.targets))
    declared = ast.literal_eval(table)
    assert sorted(declared) == sorted(NODES)
    for name, target in declared.items():
        assert target == f'panto_ros.nodes.{name}:main', name
    # The run config's table names the same modules (panto run starts them with -m).
    from panto_ros.run.config import NODE_MODULES
    assert sorted(NODE_MODULES) == sorted(NODES)
    assert tuple(NODES) == EXECUTABLES  # a new node joins the list ros2 must show


def test_ros2_pkg_executables_lists_every_node():
    """The real ``ros2 pkg executables panto_ros`` (ros2cli, /work/shared/ros2-tools)."""
    ros2 = _tool('ros2')
    if ros2 is None:
        pytest.skip('ros2 (ros2cli) is not installed: pip install --no-deps '
                    'shared/ros2-tools/*.whl (README there)')
    installed = Path(sys.prefix) / 'lib' / 'panto_ros'
    if not (installed / 'pantograph_sim').is_file():
        pytest.skip(f'panto_ros is not installed in {sys.prefix} (pip install .)')
    env = dict(os.environ)
    paths = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *paths])
    out = subprocess.run([ros2, 'pkg', 'executables', 'panto_ros'], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    listed = sorted(ln.split()[1] for ln in out.stdout.splitlines() if ln.strip())
    assert all(ln.split()[0] == 'panto_ros' for ln in out.stdout.splitlines() if ln.strip())
    assert tuple(listed) == EXECUTABLES, f'listed: {listed}'


def _tool(name):
    path = Path(sys.executable).parent / name
    return str(path) if path.exists() else shutil.which(name)


def test_wheel_has_ament_layout(tmp_path):
    out = subprocess.run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '-q', '-w',
                          str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    wheel = next(tmp_path.glob('panto_ros-*.whl'))
    with zipfile.ZipFile(wheel) as z:
        entries = {i.filename: i.external_attr >> 16 for i in z.infolist()}
    data = 'panto_ros-0.1.0.data/data/'
    assert data + 'share/ament_index/resource_index/packages/panto_ros' in entries
    assert data + 'share/panto_ros/package.xml' in entries
    assert data + 'share/panto_ros/config/pantographs/en50318_reference.yaml' in entries
    for exe in NODES:
        mode = entries[data + f'lib/panto_ros/{exe}']
        assert mode & 0o111, f'{exe} is not executable'
    assert 'panto_ros/physics/quality.py' in entries


def test_installed_prefix_serves_ros2_run():
    """Where panto_ros is pip-installed (as CI does), ros2 run's lookups must resolve."""
    from importlib import metadata
    # setuptools leaves an egg-info beside the sources when it builds; that is not an
    # install, and it may come first on sys.path, so look at every distribution found.
    installed = [d for d in metadata.distributions(name='panto_ros')
                 if Path(d.locate_file('')).resolve() != ROOT]
    if not installed:
        pytest.skip('panto_ros is not installed in this environment')
    prefix = Path(sys.prefix)
    assert (prefix / 'share/ament_index/resource_index/packages/panto_ros').is_file()
    for exe in NODES:
        path = prefix / 'lib/panto_ros' / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    # ros2 run executes the file as it is, often without the venv on PATH: the wrapper
    # must find its own prefix's Python. Start a node that way and stop it with SIGINT.
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    env = dict(os.environ, PATH='/usr/bin:/bin')
    proc = subprocess.Popen([str(prefix / 'lib/panto_ros/quality_monitor'), '--ros-args',
                             '-p', 'mode:=lockstep'], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    probe = Node('packaging_probe', context=ctx)
    try:
        deadline = time.monotonic() + 60
        while 'quality_monitor' not in probe.get_node_names():
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, 'the node never joined the graph'
            time.sleep(0.05)
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert 'current-collection quality' in out


def test_colcon_build(tmp_path):
    colcon = _tool('colcon')
    assert colcon, "colcon is missing: install the test extra, pip install '.[test]'"
    src = tmp_path / 'src' / 'panto_ros'
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.git', '.venv*', 'build', 'install', 'log', '*.egg-info', '__pycache__', 'bags'))
    out = subprocess.run([colcon, 'build', '--base-paths', 'src'], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    inst = tmp_path / 'install' / 'panto_ros'
    assert (inst / 'share/ament_index/resource_index/packages/panto_ros').is_file()
    assert (inst / 'share/panto_ros/package.xml').is_file()
    assert (inst / 'share/panto_ros/config/catenaries/simple.yaml').is_file()
    for exe in NODES:
        assert os.access(inst / 'lib/panto_ros' / exe, os.X_OK), exe
