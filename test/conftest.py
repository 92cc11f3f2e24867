"""Shared test configuration."""

import os
from pathlib import Path
import time

import pytest

# Small per-step solves are much faster on one BLAS thread (PLATFORM.md); set it before
# numpy loads in any test module.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

# Isolate DDS: one domain per test run, discovery on this machine only. Set before any
# test imports rclpy or starts a node process (children inherit the environment).
# Under pytest-xdist (pytest.ini runs two workers) every worker has its own default
# domain: the block's last two (the ``domain`` fixture hands out the first 18).
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
if os.environ.get('PANTO_TEST_DOMAIN_BASE'):
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['PANTO_TEST_DOMAIN_BASE']) + 19
                                      - _WORKER % 2)
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Tests that start nodes or talk DDS run one after the other on one worker (xdist
# ``loadgroup``): two loops side by side on two cores would stall each other's
# deadlines, and their domains come from one counter. The validation cases share one
# session cache, so they too stay on one worker. Everything else spreads over both.
SERIAL = {
    'dds': ('test/nodes/', 'test/commands/test_replay.py', 'test/commands/test_run_cli.py',
            'test/analysis/test_recorded_bag.py', 'test/test_launcher.py',
            'test/test_launch_file.py'),
    'validation': ('test/validation/',),
}


def pytest_collection_modifyitems(config, items):
    """Put each test of ``SERIAL`` into its xdist group."""
    root = Path(str(config.rootpath))
    for item in items:
        rel = Path(str(item.path)).relative_to(root).as_posix()
        for group, prefixes in SERIAL.items():
            if rel.startswith(prefixes):
                item.add_marker(pytest.mark.xdist_group(group))
                break


def wait_until(cond, timeout: float, what, poll: float = 0.02, proc=None):
    """Poll ``cond`` until truthy and return its value; never a fixed sleep.

    Fails after ``timeout`` s naming ``what`` (a text, or a callable giving one), or as
    soon as the child process ``proc`` (if given) exits, with its output.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            out = proc.stdout.read() if proc.stdout else ''
            pytest.fail(f'process exited ({proc.returncode}) while waiting for '
                        f'{what() if callable(what) else what}:\n{out}')
        time.sleep(poll)
    pytest.fail(f'timed out after {timeout:g} s waiting for '
                f'{what() if callable(what) else what}')
