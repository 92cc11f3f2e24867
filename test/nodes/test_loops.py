"""The realtime loop's parts that need no DDS: deadline clock, slack gc, memory context."""

import gc
import logging
import os
from pathlib import Path
import subprocess
import sys
import time

from panto_ros.nodes.loops import (
    DeadlineClock,
    LoopStats,
    RealtimeMemory,
    SlackCollector,
    YoungCollector,
)

ROOT = Path(__file__).resolve().parents[2]


def test_deadline_clock_never_returns_early():
    clock = DeadlineClock(spin_ns=200_000)
    late = []
    for _ in range(50):
        deadline = time.monotonic_ns() + 1_000_000
        woke = clock.until(deadline)
        assert woke >= deadline
        assert time.monotonic_ns() >= deadline
        late.append(woke - deadline)
    # The spin ends at the deadline; the median wake-up is within a few us of it even on
    # a loaded machine (scheduling noise shows in the tail only).
    assert sorted(late)[len(late) // 2] < 100_000


def test_deadline_clock_past_deadline_returns_at_once():
    clock = DeadlineClock(spin_ns=150_000)
    start = time.monotonic_ns()
    clock.until(start - 1_000_000)
    assert time.monotonic_ns() - start < 1_000_000


def test_realtime_memory_freezes_and_disables_gc_then_restores():
    assert gc.isenabled()
    with RealtimeMemory(logging.getLogger('test'), lock=False):
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 1000  # the imported modules at least
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_slack_collector_collects_only_with_slack():
    stats = LoopStats()
    collector = SlackCollector(stats, budget_ns=300_000)
    with RealtimeMemory(logging.getLogger('test'), lock=False):
        junk = [[] for _ in range(2000)]  # tracked containers: the young count grows
        assert gc.get_count()[0] >= 700
        collector.collect(slack_ns=100_000)
        assert stats.gc_runs == 0
        collector.collect(slack_ns=500_000)
        assert stats.gc_runs == 1
        assert gc.get_count()[0] < 700
        del junk


def test_slack_collector_forced_when_the_young_generation_runs_away():
    stats = LoopStats()
    collector = SlackCollector(stats, budget_ns=300_000, force_after=5000)
    with RealtimeMemory(logging.getLogger('test'), lock=False):
        junk = [[] for _ in range(6000)]
        collector.collect(slack_ns=0)
        assert stats.gc_runs == 1
        del junk


RESIDENT_CHECK = """
from panto_ros.nodes.loops import LoopStats


def rss():
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * 4096


before = rss()
stats = LoopStats()
created = rss() - before
before = rss()
for ring in (stats.jitter, stats.work, stats.delay, stats.sent_at):
    ring[::512] = 1
print(created, rss() - before)
"""


def test_loop_stats_rings_are_resident():
    # In a fresh interpreter: in a process that has freed large arrays before (any test
    # worker), glibc serves 8 MB from pages already resident and the RSS cannot tell.
    out = subprocess.run([sys.executable, '-c', RESIDENT_CHECK], capture_output=True,
                         text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr
    created, written = (int(v) for v in out.stdout.split())
    # 4 rings of 8 MB touched at creation: resident from the start...
    assert created > 0.9 * 4 * 8 * 2**20
    # ...so writing into them later during a run grows nothing.
    assert written < 2**20


def test_recent_samples_of_a_ring_across_the_wrap():
    import numpy as np

    from panto_ros.nodes.loops import RING, _recent
    ring = np.arange(RING)
    assert list(_recent(ring, 10, None)) == list(range(10))
    assert list(_recent(ring, 10, 3)) == [7, 8, 9]
    assert list(_recent(ring, 10, 50)) == list(range(10))
    # RING + 5 writes: the last 8 went to the ring's last 3 slots, then slots 0..4.
    assert list(_recent(ring, RING + 5, 8)) == [RING - 3, RING - 2, RING - 1, 0, 1, 2, 3, 4]


def test_young_collector_never_runs_a_full_collection():
    """Automatic gc off; young collections when due; a due full one freezes instead."""
    full = []

    def watch(phase, info):
        if phase == 'start' and info['generation'] == 2:
            full.append(info)
    col = YoungCollector()
    was = gc.isenabled()
    frozen = gc.get_freeze_count()
    gc.callbacks.append(watch)
    try:
        col.start()
        assert not gc.isenabled()
        gc.collect(0)
        col.collect()
        assert col.runs == 0  # nothing due just after a collection
        t0, t1, t2 = gc.get_threshold()
        garbage = []
        for _ in range(2 * t0 * t1 * t2):  # twice what CPython needs to want gen 2
            a = []
            a.append(a)  # a cycle: only the collector frees it
            garbage.append(None)
            col.collect()
        assert col.runs >= t1 * t2, col.as_dict()
        assert col.freezes >= 1 and full == [], (col.as_dict(), full)
        assert gc.get_freeze_count() > frozen
        col.stop()
        assert gc.isenabled() == was
    finally:
        gc.callbacks.remove(watch)
        gc.unfreeze()
        if was:
            gc.enable()
