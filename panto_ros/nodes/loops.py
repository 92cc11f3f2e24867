"""The two loops of pantograph_sim: lockstep (driven by the wire) and realtime (a clock).

``LockstepLoop`` advances one step per arriving wire state, re-sends an unanswered force
and looks for a lost answer in the reader; ``RealtimeLoop`` ticks on absolute deadlines
of the monotonic clock in its own thread. Both count into the node's ``LoopStats``.
The protocol (handshake, re-sends, watchdog) is described in docs/hil_protocol.md.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass, field
import os
import threading
import time

import numpy as np
from rclpy.duration import Duration

from panto_ros.nodes.common import step_ns, take_pending

RING = 1 << 20  # timing samples kept (about 17 min at 1 kHz)


def _ring() -> np.ndarray:
    return np.zeros(RING, dtype=np.int64)


@dataclass
class LoopStats:
    """Counters and timing rings of one pantograph_sim run (wall times: monotonic s)."""

    commands: int = 0  # actuator commands accepted
    rejected: int = 0  # actuator commands refused
    bad_wire: int = 0  # wire states without a usable contact_wire entry
    retransmits: int = 0  # contact_force samples sent again (t0 and later steps)
    polled: int = 0  # wire states taken by the overdue poll, not by the executor
    polled_age: float = 0.0  # longest such a state had waited in the reader (s)
    watchdog_trips: int = 0
    ticks: int = 0  # steps taken by the loop (realtime: ticks)
    overruns: int = 0  # realtime ticks whose work ended after the next deadline
    slips: int = 0  # realtime backlogs dropped
    stale_ticks: int = 0  # realtime ticks run on a stale wire state
    closed_ticks: int = 0  # realtime ticks whose previous answer came in time
    first_late_tick: int | None = None
    diag_ticks: int = 0  # ticks and overruns at the previous diagnostics
    diag_overruns: int = 0
    delays: int = 0  # loop delays measured
    jitter: np.ndarray = field(default_factory=_ring)  # wake-up lateness (ns)
    delay: np.ndarray = field(default_factory=_ring)  # force out -> its wire back (ns)
    sent_at: np.ndarray = field(default_factory=_ring)  # monotonic ns a step's force left
    created: float = field(default_factory=time.monotonic)
    last_sent: float = field(default_factory=time.monotonic)
    step_wall: float = field(default_factory=time.monotonic)  # step's first force out
    started_wall: float | None = None
    finished_wall: float | None = None

    def sent(self, n: int) -> None:
        """Note that the force of step ``n`` went out now."""
        self.last_sent = time.monotonic()
        self.sent_at[n % RING] = time.monotonic_ns()

    def answered(self, k: int, n: int, now_ns: int) -> None:
        """Record the loop delay of the wire state for step ``k`` (the sim is at ``n``)."""
        if 0 < k <= n and self.sent_at[k % RING]:
            self.delay[self.delays % RING] = now_ns - self.sent_at[k % RING]
            self.sent_at[k % RING] = 0
            self.delays += 1

    def wall_time(self) -> float:
        """Wall seconds from the loop closing to its end (or now)."""
        if self.started_wall is None:
            return 0.0
        return (self.finished_wall or time.monotonic()) - self.started_wall

    def delay_us(self) -> dict:
        """Percentiles of the loop delay (us)."""
        return percentiles_us(self.delay[:min(self.delays, RING)])

    def jitter_us(self) -> dict:
        """Percentiles of the realtime wake-up lateness (us)."""
        return percentiles_us(self.jitter[:min(self.ticks, RING)])

    def overruns_since_last(self) -> tuple[int, int]:
        """Ticks and overruns since the previous call (for the diagnostics period)."""
        ticks, overruns = self.ticks - self.diag_ticks, self.overruns - self.diag_overruns
        self.diag_ticks, self.diag_overruns = self.ticks, self.overruns
        return ticks, overruns


def percentiles_us(samples_ns: np.ndarray) -> dict:
    """p50, p99 and max of nanosecond samples, in microseconds."""
    if samples_ns.size == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    p50, p99 = np.percentile(samples_ns, [50, 99])
    return {'p50': float(p50) / 1e3, 'p99': float(p99) / 1e3,
            'max': float(samples_ns.max()) / 1e3}


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class AbsoluteSleeper:
    """Sleep until an absolute CLOCK_MONOTONIC deadline (clock_nanosleep, TIMER_ABSTIME)."""

    CLOCK_MONOTONIC = 1
    TIMER_ABSTIME = 1

    def __init__(self):
        self._fn = None
        try:
            libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
            fn = libc.clock_nanosleep
            fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                           ctypes.c_void_p]
            fn.restype = ctypes.c_int
            self._fn = fn
        except (OSError, AttributeError):
            self._fn = None  # falls back to time.sleep on the remaining interval

    def until(self, deadline_ns: int) -> None:
        """Return at (or just after) ``deadline_ns`` of time.monotonic_ns()."""
        if self._fn is not None:
            ts = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
            while self._fn(self.CLOCK_MONOTONIC, self.TIMER_ABSTIME, ctypes.byref(ts),
                           None) == 4:  # EINTR: a signal arrived, sleep on
                pass
            return
        remaining = deadline_ns - time.monotonic_ns()
        if remaining > 0:
            time.sleep(remaining / 1e9)


class LockstepLoop:
    """One step per wire state of the current step; nothing else moves time."""

    mode = 'lockstep'
    publishes_clock = True

    def __init__(self, node):
        self.node = node

    def start(self, z: float, v: float) -> None:
        """Take the first step on the t0 wire."""
        self.step(z, v)

    def on_wire(self, t_ns: int, z: float, v: float) -> None:
        """Step on the answer to the current step; re-sent answers are ignored."""
        node = self.node
        if t_ns != step_ns(node.n, node.cfg.rate_hz):
            return
        if node.n_steps is not None and node.n >= node.n_steps:
            node.complete()
        else:
            self.step(z, v)

    def step(self, z: float, v: float) -> None:
        """Advance the pantograph to the next step and publish it."""
        node, stats = self.node, self.node.stats
        if node.stale:
            node.stale = False
            node.get_logger().info(f'catenary answering again at step {node.n}')
        fa = node.command
        f = node.side.advance(z, v, fa)
        node.n += 1
        stats.ticks += 1
        stats.step_wall = time.monotonic()
        node.publish_force(node.n, f)
        node.publish_state(node.n, fa)

    def supervise(self, now: float) -> None:
        """Look for an overdue answer in the reader, re-send, raise the watchdog."""
        node, stats, cfg = self.node, self.node.stats, self.node.cfg
        if now - stats.last_sent > cfg.watchdog_s:
            # Overdue: the answer may be in the reader without an executor event.
            n_before = node.n
            got, age = take_pending(node.sub_wire, node.on_wire)
            if got:
                stats.polled += got
                stats.polled_age = max(stats.polled_age, age)
                node.get_logger().warning(
                    f'took {got} wire state(s) at step {n_before} that the executor had '
                    f'not delivered, {age * 1e3:.0f} ms in the reader ({stats.polled} so '
                    'far)', throttle_duration_sec=1.0)
            if node.state != 'running':
                return
            now = time.monotonic()
        waited = now - stats.last_sent
        if waited > cfg.retry_s:
            stats.retransmits += 1
            node.publish_force(node.n, node.side.force)
        if waited > cfg.watchdog_s and not node.stale:
            node.stale = True
            stats.watchdog_trips += 1
        if node.stale:
            node.get_logger().error(
                f'no wire/excitation for step {node.n} for {now - stats.step_wall:.1f} s '
                f'({stats.retransmits} re-sends so far): the catenary is not answering',
                throttle_duration_sec=2.0)

    def stop(self) -> None:
        """Nothing to stop: the loop moves only on arriving wire states."""

    def flush(self) -> None:
        """Wait until every reliable listener holds every sample (they may lag)."""
        node = self.node
        for pub in (node.pub_force, node.pub_state, node.pub_clock):
            if pub is not None and not pub.wait_for_all_acked(Duration(seconds=5.0)):
                node.get_logger().warning(f'{pub.topic_name}: not every subscriber '
                                          'acknowledged the last samples within 5 s')

    def stale_text(self) -> str:
        """Diagnostics message while the watchdog is up."""
        return 'catenary not answering'

    def timing(self) -> dict:
        """Figures only this loop has (none)."""
        return {}

    def summary(self, tm: dict) -> str:
        """Part of the closing log line."""
        return f'; {tm["steps_per_wall_s"]:.0f} steps/s'


class RealtimeLoop:
    """Tick k integrates t_k-1 -> t_k on the newest wire, at absolute deadlines."""

    mode = 'realtime'
    publishes_clock = False

    def __init__(self, node):
        self.node = node
        self._thread = None
        self._stop = threading.Event()

    def start(self, z: float, v: float) -> None:
        """Start the tick thread."""
        self._thread = threading.Thread(target=self._run, name='tick', daemon=True)
        self._thread.start()

    def on_wire(self, t_ns: int, z: float, v: float) -> None:
        """Nothing: the tick thread reads the newest wire state itself."""

    def supervise(self, now: float) -> None:
        """Nothing: the tick thread runs the watchdog on simulated time."""

    def stop(self) -> None:
        """Stop the tick thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def flush(self) -> None:
        """Nothing: best-effort listeners acknowledge nothing."""

    def stale_text(self) -> str:
        """Diagnostics message while the watchdog is up."""
        return 'wire/excitation stale: ' + self.node.cfg.watchdog_action

    def timing(self) -> dict:
        """Tick figures of the report."""
        s = self.node.stats
        return {'ticks': s.ticks, 'overruns': s.overruns,
                'overrun_rate': s.overruns / s.ticks if s.ticks else 0.0,
                'slips': s.slips, 'stale_ticks': s.stale_ticks,
                'closed_ticks': s.closed_ticks, 'first_late_tick': s.first_late_tick,
                'jitter_us': s.jitter_us()}

    def summary(self, tm: dict) -> str:
        """Part of the closing log line."""
        j = tm['jitter_us']
        return (f'; overruns {tm["overruns"]} ({100 * tm["overrun_rate"]:.3f} %), '
                f'jitter p50 {j["p50"]:.0f} us p99 {j["p99"]:.0f} us max '
                f'{j["max"]:.0f} us, slips {tm["slips"]}')

    def _priority(self) -> None:
        prio = self.node.cfg.realtime_priority
        if prio > 0:
            try:  # pid 0: this thread (Linux schedules threads)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            except (OSError, AttributeError) as exc:
                self.node.get_logger().warning(f'SCHED_FIFO {prio} refused ({exc}); '
                                               'ticking with normal scheduling')

    def _run(self) -> None:
        node, stats, cfg = self.node, self.node.stats, self.node.cfg
        self._priority()
        sleeper = AbsoluteSleeper()
        period = 1e9 / cfg.rate_hz
        t0 = time.monotonic_ns()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + int(round(k * period))
            sleeper.until(deadline)
            stats.jitter[stats.ticks % RING] = time.monotonic_ns() - deadline
            f, fa = self._tick(k)
            node.n = k
            node.publish_force(k, f)
            node.publish_state(k, fa)
            stats.ticks += 1
            end = time.monotonic_ns()
            if end > deadline + period:
                stats.overruns += 1
            if (end - deadline) > cfg.max_lag_ticks * period:
                behind = int((end - deadline) // period)
                stats.slips += 1
                t0 += behind * int(round(period))
                node.get_logger().warning(f'{behind} ticks behind schedule: dropped the '
                                          f'backlog (slip {stats.slips})',
                                          throttle_duration_sec=1.0)
            if node.n_steps is not None and k >= node.n_steps:
                node.complete()
                return

    def _tick(self, k: int) -> tuple[float, float]:
        """Integrate t_k-1 -> t_k; return the contact force and the actuator force."""
        node, stats, cfg = self.node, self.node.stats, self.node.cfg
        t_ns, z, v, _ = node.wire
        t_start = step_ns(k - 1, cfg.rate_hz)
        age = (t_start - t_ns) / 1e9
        if t_ns == t_start:
            stats.closed_ticks += 1  # the answer to the previous tick came in time
        elif stats.first_late_tick is None:
            stats.first_late_tick = k
        fa = node.command
        if age > cfg.watchdog_s:
            if not node.stale:
                node.stale = True
                stats.watchdog_trips += 1
                node.get_logger().error(f'wire/excitation stale ({age * 1e3:.1f} ms old at '
                                        f't={t_start / 1e9:.3f} s): {cfg.watchdog_action}')
                if cfg.watchdog_action == 'zero_command':
                    node.command = 0.0
            if cfg.watchdog_action == 'zero_command':
                fa = 0.0
            z_use, v_use = z, 0.0  # hold: no extrapolation into the unknown
            stats.stale_ticks += 1
        else:
            if node.stale:
                node.stale = False
                node.get_logger().info(f'wire/excitation fresh again at '
                                       f't={t_start / 1e9:.3f} s')
            z_use, v_use = z + v * max(age, 0.0), v
        return node.side.advance(z_use, v_use, fa), fa


LOOPS = {'lockstep': LockstepLoop, 'realtime': RealtimeLoop}
