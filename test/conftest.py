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
# domain: the block's last two (the ``domain`` fixture hands out the first 14).
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
if os.environ.get('PANTO_TEST_DOMAIN_BASE'):
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['PANTO_TEST_DOMAIN_BASE']) + 19
                                      - _WORKER % 2)
# Without a base: 2-17, below the domains the fixtures hand out (20-199).
os.environ.setdefault('ROS_DOMAIN_ID', str(2 + os.getpid() % 8 * 2 + _WORKER % 2))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Tests that start nodes or talk DDS and whose outcome depends on the wall clock
# (realtime loops, deadlines, stall detection) run last, once the computations are
# done (pytest.ini keeps this order), one after the other on one worker (xdist
# ``loadgroup`` 'dds') and alone on the machine (the lock below): a loop beside a busy
# core misses its deadlines. Those that do not (lockstep loops, a node's start and
# stop, parameters, replays: ``SHARED_DDS``) run first, beside the computations, one
# module per group (a module's fixtures may own a domain), each worker on domains of its
# own (test/nodes/conftest.py). The validation cases share one session cache, so they stay
# on one worker. The quick modules go just before the node tests, so that the
# computations still running when those start are short ones.
SERIAL = {
    'validation': ('test/validation/',),
    'dds': ('test/nodes/', 'test/commands/test_replay.py', 'test/commands/test_run_cli.py',
            'test/analysis/test_recorded_bag.py', 'test/test_launcher.py',
            'test/test_launch_file.py'),
}
#: Node tests (modules, or single tests) whose outcome does not depend on the wall clock.
SHARED_DDS = (
    'test/nodes/test_lockstep.py', 'test/nodes/test_rig_start.py',
    'test/nodes/test_ros2_tools.py',
    'test/nodes/test_two_pantographs.py', 'test/commands/test_replay.py',
    'test/nodes/test_rig_run.py', 'test/nodes/test_raw.py', 'test/nodes/test_recorder.py',
    'test/nodes/test_take_pending.py', 'test/nodes/test_monitor_poll.py',
    'test/nodes/test_catenary_gap.py', 'test/nodes/test_deviation_lockstep.py',
    'test/test_launch_file.py', 'test/analysis/test_recorded_bag.py',
    'test/nodes/test_rig.py::test_lockstep_virtual_rig_equals_batch',
    'test/nodes/test_wrong_rig.py', 'test/nodes/test_rig_frf.py',
    'test/nodes/test_rig.py::test_each_limit_trips_and_parks',
    'test/nodes/test_rig.py::test_wrong_order_transitions_are_refused',
    'test/nodes/test_hil_run.py::test_panto_run_lockstep_bag',
    'test/nodes/test_faults.py::test_lockstep_live_report_equals_analyze',
    'test/nodes/test_faults.py::test_second_run_on_the_domain_is_refused',
    'test/nodes/test_faults.py::test_foreign_publisher_is_refused_and_degrades',
    'test/nodes/test_faults.py::test_bag_write_failures_exit_5_without_tracebacks',
)
QUICK = ('test/bag/', 'test/analysis/', 'test/test_config.py', 'test/physics/test_quality.py')


def pytest_sessionstart(session):
    """Compile the numba kernels once, in the main process, before any test runs.

    A fresh install compiles them on first use (10-14 s here), cached on disk: left to
    the first test that steps a line or configures a rig bridge, that time would fall
    inside a node's start or a lockstep timeout. The workers then load the cache.
    """
    if os.environ.get('PYTEST_XDIST_WORKER'):
        return
    from panto_ros.physics.catenary import kernels
    from panto_ros.physics.rig import kernels as rig_kernels
    kernels.warm_up()
    rig_kernels.warm_up()


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the groups
def pytest_collection_modifyitems(config, items):
    """Group the ``SERIAL`` tests and put the wall-clock node tests last.

    Order: shared node tests and computations, quick ones, wall-clock node tests.
    """
    root = Path(str(config.rootpath))
    rank = {}
    for item in items:
        rel = Path(str(item.path)).relative_to(root).as_posix()
        group = next((g for g, prefixes in SERIAL.items() if rel.startswith(prefixes)), None)
        shared = group == 'dds' and _shared(rel, item.name)
        if shared:
            item.add_marker(pytest.mark.xdist_group(f'dds-shared:{rel}'))
        elif group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
        if shared:
            # First: they run beside the computations (both hold the lock shared), so
            # the wall-clock node tests, alone at the end, wait for neither.
            rank[item.nodeid] = -1
        elif group == 'dds':
            rank[item.nodeid] = 2
        elif group is None and rel.startswith(QUICK):
            rank[item.nodeid] = 1
        else:
            rank[item.nodeid] = 0
    items.sort(key=lambda item: rank[item.nodeid])  # stable: collection order in a rank


def _shared(rel: str, name: str) -> bool:
    base = name.split('[', 1)[0]
    return any(rel == entry or f'{rel}::{base}' == entry for entry in SHARED_DDS)


def _is_node_test(item) -> bool:
    """Tell whether a node test must run alone on the machine (group 'dds')."""
    return any(m.args[:1] == ('dds',) for m in item.iter_markers('xdist_group'))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Under xdist, let no wall-clock node test run beside any other test.

    The node tests start once every computation is handed out, but the other worker may
    still be finishing its last ones. Each test holds a lock of this test run for its
    setup, call and teardown: shared by computations and SHARED_DDS tests, exclusive by
    the other node tests.
    """
    path = _run_lock()
    if path is None:
        yield
        return
    import fcntl
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if _is_node_test(item) else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # drops the lock


def _run_lock() -> Path | None:
    import tempfile
    uid = os.environ.get('PYTEST_XDIST_TESTRUNUID')
    return Path(tempfile.gettempdir()) / f'panto_ros-tests-{uid}.lock' if uid else None


def pytest_unconfigure(config):
    """Remove the lock file: a worker leaves when no test is left for it."""
    path = _run_lock()
    if path is not None:
        path.unlink(missing_ok=True)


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
