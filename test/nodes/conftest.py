"""Fixtures for the end-to-end node tests: an isolated DDS domain per test, a probe node.

Every test gets its own ROS_DOMAIN_ID (and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), so
runs in parallel or one after the other never see each other's samples. Waits are on
conditions with deadlines, never fixed sleeps. Tests marked ``slow`` (the
long end-to-end runs) run by default; deselect them with ``-m "not slow"``.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
import subprocess
import sys
import threading

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from ..conftest import wait_until  # noqa: F401 (the one helper, re-exported here)

ROOT = Path(__file__).resolve().parents[2]
# PANTO_TEST_DOMAIN_BASE pins a block of 20 domains, so that test runs started side by
# side on one machine (several work trees) can never share a domain.
_BASE = int(os.environ.get('PANTO_TEST_DOMAIN_BASE', '0')) or None
# Two xdist workers may run node tests at once (test/conftest.py SHARED_DDS): each hands
# out domains of its own half, 7 of the block's first 14 with a base, else 40 of 20-99.
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0) % 2
_DOMAINS = itertools.count(_BASE + 7 * _WORKER if _BASE else
                           20 + 40 * _WORKER + (os.getpid() * 7) % 40)


def next_domain() -> int:
    """Return the next DDS domain of this worker's half (see ``_DOMAINS``)."""
    d = next(_DOMAINS)
    if _BASE:
        # 14-15: test_replay's and test_recorder's module domains; 18-19: the xdist
        # workers' defaults (test/conftest.py).
        return _BASE + 7 * _WORKER + (d - _BASE) % 7
    return 20 + 40 * _WORKER + (d - 20) % 40


@pytest.fixture
def domain(monkeypatch):
    """Give the test a DDS domain of its own, set in the environment the nodes inherit."""
    d = next_domain()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(d))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('OPENBLAS_NUM_THREADS', '1')
    return d


class Probe:
    """A node in the test process, spun in a thread, on the test's domain."""

    def __init__(self, domain: int, name: str = 'probe'):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if self._stop.is_set():
                    return
                raise

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe(domain):
    p = Probe(domain)
    yield p
    p.close()


def panto(*args, env=None, **kw) -> subprocess.Popen:
    """Start ``panto`` from the source tree as a child process (stdout+stderr piped)."""
    e = dict(os.environ if env is None else env)
    e['PYTHONPATH'] = os.pathsep.join([str(ROOT), e.get('PYTHONPATH', '')])
    return subprocess.Popen([sys.executable, '-m', 'panto_ros.cli', *args], env=e,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=kw.pop('cwd', None), **kw)


class Output:
    """Collects a child's output lines in a thread; wait for a line."""

    def __init__(self, proc: subprocess.Popen):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def wait_for(self, text: str, timeout: float) -> str:
        return wait_until(lambda: next((ln for ln in self.lines if text in ln), None),
                          timeout, repr(text) + ' in the output:\n' + self.text())

    def text(self) -> str:
        return '\n'.join(self.lines)

    def join(self, timeout=5):
        self._thread.join(timeout)


#: Node parameters of a lockstep run whose probe reads contact_force and
#: wire/excitation: the probe counts among the readers the nodes wait for.
PROBE_WAITS = {'pantograph_sim': {'wait_for': ['contact_force>=3']},
               'catenary': {'wait_for': ['train/odometry>=1', 'wire/excitation>=2',
                                         '/line/geometry>=1']}}


def run_to_the_probe(plan, rec: dict) -> None:
    """Run a lockstep ``plan`` to its end; wait until the probe has every step's sample.

    ``rec`` holds the probe's ``force`` and ``wire`` records, each ``(stamp_ns, ...)``;
    both must carry the t0 sample and one per step, stamped at 1 ms.
    """
    from panto_ros.run.exits import Outcome
    from panto_ros.run.outcome import run
    out = run(plan, timeout=180, echo=None, log=None, handle_signals=False)
    assert out.outcome is Outcome.FINISHED, (out.outcome, out.node, out.codes, out.tails)
    assert all(c == 0 for c in out.codes.values()), (out.codes, out.tails)
    steps = plan.steps
    wait_until(lambda: len(rec['force']) >= steps + 1 and len(rec['wire']) >= steps + 1, 60,
               lambda: f'every sample at the probe ({steps} steps; got '
               f'{ {k: len(v) for k, v in rec.items()} })')
    assert [t for t, *_ in rec['force']] == [round(i * 1e6) for i in range(steps + 1)]
