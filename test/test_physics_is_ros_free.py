"""The physics core must import and run without ROS, and read no files.

Two checks: importing every physics module loads no ROS module, and the source of every
physics module (imports inside functions included, which an import check never runs)
names no ROS package and no panto_ros module outside panto_ros.physics: the file
loading (panto_ros.config), the nodes and the command line are edges around the core.
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PHYSICS = ROOT / 'panto_ros' / 'physics'
#: The edges named (any panto_ros module outside panto_ros.physics is refused as well).
EDGES = ('panto_ros.config', 'panto_ros.nodes', 'panto_ros.commands', 'panto_ros.cli',
         'panto_ros.launcher', 'panto_ros.run', 'panto_ros.bag')
#: ROS packages (any top-level ``*_msgs``, ``*_srvs``, ``*_interfaces`` as well).
ROS = ('rclpy', 'rosidl_runtime_py', 'rcl_interfaces', 'launch', 'launch_ros',
       'ament_index_python')

CODE = """
import importlib, pkgutil, sys
import panto_ros.physics as physics
for mod in pkgutil.walk_packages(physics.__path__, 'panto_ros.physics.'):
    importlib.import_module(mod.name)
import panto_ros.config, panto_ros.validation, panto_ros.commands.simulate
bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py'))
print(bad)
sys.exit(1 if bad else 0)
"""


def test_physics_imports_no_rclpy():
    out = subprocess.run([sys.executable, '-c', CODE], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def refused(name: str) -> str | None:
    """Return why the core may not import module ``name``, or None if it may."""
    top = name.split('.')[0]
    if top == 'panto_ros':
        if name == 'panto_ros.physics' or name.startswith('panto_ros.physics.'):
            return None
        edge = next((e for e in EDGES if name == e or name.startswith(e + '.')), None)
        return f'the edge {edge}' if edge else 'a panto_ros module outside the core'
    if top in ROS or top.endswith(('_msgs', '_srvs', '_interfaces')):
        return 'a ROS package'
    return None


def imported_names(source: str, module: str) -> list[tuple[int, str]]:
    """Return (line, module name) of every import in ``source``, wherever it stands.

    ``module`` is the dotted name of the source's module, for relative imports.
    ``importlib.import_module`` and ``__import__`` with a literal name count too.
    """
    package = module.split('.')
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = '.'.join(package[:len(package) - node.level])
                name = f'{base}.{node.module}' if node.module else base
            else:
                name = node.module
            out.append((node.lineno, name))
            # ``from panto_ros import config`` imports the module panto_ros.config.
            out += [(node.lineno, f'{name}.{a.name}') for a in node.names]
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and getattr(node.func, 'attr', getattr(node.func, 'id', None))
              in ('import_module', '__import__')):
            out.append((node.lineno, node.args[0].value))
    return out


def physics_modules() -> list[tuple[Path, str]]:
    """Return (path, dotted module name) of every module under panto_ros/physics."""
    out = []
    for path in sorted(PHYSICS.rglob('*.py')):
        parts = list(path.relative_to(ROOT).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts = parts[:-1] + ['__init__']  # relative imports count from the package
        out.append((path, '.'.join(parts)))
    return out


def test_physics_source_imports_no_edge_and_no_ros():
    modules = physics_modules()
    assert len(modules) > 30  # the scan sees the whole core
    bad = {}
    for path, module in modules:
        for line, name in imported_names(path.read_text(encoding='utf-8'), module):
            why = refused(name)
            where = f'{path.relative_to(ROOT)}:{line}'
            if why and where not in bad:  # the module, not each name taken from it
                bad[where] = f'{where} imports {name} ({why})'
    assert not bad, 'the physics core must stay pure:\n' + '\n'.join(bad.values())


@pytest.mark.parametrize('source, name', [
    ('def f():\n    from panto_ros.config import read_yaml\n', 'panto_ros.config'),
    ('def f():\n    from ...config import resolve\n', 'panto_ros.config'),
    ('from panto_ros import nodes\n', 'panto_ros.nodes'),
    ('import rclpy.node\n', 'rclpy.node'),
    ('class A:\n    def f(self):\n        import std_msgs.msg\n', 'std_msgs.msg'),
    ("import importlib\nm = importlib.import_module('panto_ros.run.plan')\n",
     'panto_ros.run.plan'),
])
def test_the_scan_finds_lazy_and_relative_imports(source, name):
    found = imported_names(source, 'panto_ros.physics.rig.x')
    assert name in [n for _, n in found], found
    assert refused(name) is not None
    # What the core does import passes.
    ok = imported_names('from panto_ros.physics.params import ParamReader\n'
                        'from . import bridge\nimport numpy\n', 'panto_ros.physics.rig.x')
    assert [refused(n) for _, n in ok] == [None] * len(ok), ok
