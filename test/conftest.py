"""Shared test configuration."""

import os
import time

import pytest

# Small per-step solves are much faster on one BLAS thread (PLATFORM.md); set it before
# numpy loads in any test module.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

# Isolate DDS: one domain per test run, discovery on this machine only. Set before any
# test imports rclpy or starts a node process (children inherit the environment).
if os.environ.get('PANTO_TEST_DOMAIN_BASE'):
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['PANTO_TEST_DOMAIN_BASE']) + 19)
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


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
