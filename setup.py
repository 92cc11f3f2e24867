"""Build script for panto_ros, an ament_python package that also installs with pip.

colcon (ament_python) puts console scripts in lib/panto_ros through setup.cfg. pip
ignores setup.cfg's install_scripts and puts them in bin/, so when a wheel is built
this script also ships small executables under lib/panto_ros as data files, which is
where ``ros2 run panto_ros <exe>`` looks on that prefix.
"""

import glob
import os
import sys

from setuptools import find_packages, setup

PACKAGE = 'panto_ros'
#: One executable per node module with a main() (test_packaging checks that none is
#: missing: ``ros2 run`` and the launch file find nodes only here).
NODES = {
    'pantograph_sim': 'panto_ros.nodes.pantograph_sim:main',
    'catenary': 'panto_ros.nodes.catenary:main',
    'quality_monitor': 'panto_ros.nodes.quality_monitor:main',
    'recorder': 'panto_ros.nodes.recorder:main',
    'rig_bridge': 'panto_ros.nodes.rig_bridge:main',
    'virtual_rig': 'panto_ros.nodes.virtual_rig:main',
}
# pip copies data files verbatim (no shebang rewriting), so the wrapper finds the
# Python of its own prefix (<prefix>/lib/panto_ros/<exe> -> <prefix>/bin/python3) rather
# than whichever python3 comes first on PATH.
WRAPPER = """#!/bin/sh
# ros2 run entry point for {name}, installed by pip: run it with this prefix's Python.
prefix=$(cd "$(dirname "$0")/../.." && pwd)
python="$prefix/bin/python3"
[ -x "$python" ] || python=python3
exec "$python" -c 'import sys; from {module} import {func}; sys.exit({func}())' "$@"
"""


def tree(src, dest):
    """data_files entries for every file under ``src``, kept in its folders under dest."""
    out = {}
    for path in sorted(glob.glob(os.path.join(src, '**', '*'), recursive=True)):
        if os.path.isfile(path):
            rel = os.path.dirname(os.path.relpath(path, src))
            out.setdefault(os.path.join(dest, rel) if rel else dest, []).append(path)
    return sorted(out.items())


def wheel_wrappers():
    """Write lib/panto_ros executables for a pip (wheel) build; none for colcon."""
    if 'bdist_wheel' not in sys.argv:
        return []
    folder = os.path.join('build', 'ros2run')
    os.makedirs(folder, exist_ok=True)
    files = []
    for name, target in NODES.items():
        module, func = target.split(':')
        path = os.path.join(folder, name)
        with open(path, 'w', encoding='utf-8') as f:
            f.write(WRAPPER.format(name=name, module=module, func=func))
        os.chmod(path, 0o755)
        files.append(path)
    return [(os.path.join('lib', PACKAGE), files)]


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
    ('share/' + PACKAGE, ['package.xml']),
    *tree('config', 'share/' + PACKAGE + '/config'),
    *tree('launch', 'share/' + PACKAGE + '/launch'),
    *wheel_wrappers(),
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=data_files,
    python_requires='>=3.10',
    install_requires=[
        'ros-jazzy-rclpy[fastrtps]>=7.1,<8',
        'ros-jazzy-common-interfaces>=5.3,<6',
        'numpy>=1.24,<3',
        'scipy>=1.10,<2',
        'pyyaml>=6,<7',
        'mcap>=1.2,<2',
        'mcap-ros2-support>=0.5,<1',
        'zstandard>=0.21',
        'lz4>=4',
        'threadpoolctl>=3',
        'tqdm>=4.60',
    ],
    extras_require={
        'test': ['pytest>=7', 'pytest-rerunfailures>=14', 'pytest-xdist>=3.5', 'ruff>=0.4',
                 'rosbags>=0.10',
                 'matplotlib>=3.7', 'colcon-common-extensions>=0.3', 'dask[distributed]>=2024.1'],
        'plot': ['matplotlib>=3.7'],
        'cluster': ['dask[distributed]>=2024.1'],
    },
    zip_safe=True,
    maintainer='panto_ros maintainers',
    maintainer_email='maintainers@panto-ros.dev',
    description='Hardware-in-the-loop pantograph-catenary simulator for ROS 2 Jazzy.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'panto = panto_ros.cli:main',
            *(f'{name} = {target}' for name, target in NODES.items()),
        ],
        # ros2 launch exits with the run's exit code (launch alone exits 0 or 1).
        'ros2launch.option': ['panto_ros_exit_code = panto_ros.launch_exit:ExitCode'],
    },
)
