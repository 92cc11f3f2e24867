"""The two loops of pantograph_sim: lockstep (driven by the wire) and realtime (a clock).

``LockstepLoop`` advances one step per arriving wire state, re-sends an unanswered force
and looks for a lost answer in the reader; ``RealtimeLoop`` ticks on absolute deadlines
of the monotonic clock in its own thread. Both count into the node's ``LoopStats``.
The protocol (handshake, re-sends, watchdog) is described in docs/hil_protocol.md.

What keeps the realtime tick on time over a long run (the usual recipe of a Linux
realtime loop, e.g. the rt-tests ``cyclictest`` measurement loop and the Linux
Foundation's "HOWTO build a basic cyclic application", applied to CPython):

- ``DeadlineClock``: clock_nanosleep(TIMER_ABSTIME) to ``spin_us`` before the deadline,
  then a busy wait to it. The kernel's wake-up latency (tens of us, more under load)
  falls inside the spin; the spin itself costs ``spin_us`` of CPU per tick. The sleep
  releases the GIL, so the executor thread takes its wire states meanwhile.
- ``RealtimeMemory``: the heap that exists when the loop starts (modules, model,
  messages) is moved out of the collector's sight (``gc.freeze``) and the automatic
  collector is switched off, so no collection can start inside a tick; a
  ``SlackCollector`` runs the young generations in the tick's slack instead. The
  pages are locked (``mlockall``) when the process may, so none is paged out.
- The rings of ``LoopStats`` are touched when created, so their pages are counted in
  the resident set from the start and no page fault happens inside a tick.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass, field
import gc
import os
import sys
import threading
import time

import numpy as np
from rclpy.duration import Duration

from panto_ros.nodes.common import step_ns, take_pending

RING = 1 << 20  # timing samples kept (about 17 min at 1 kHz)


def _ring() -> np.ndarray:
    ring = np.empty(RING, dtype=np.int64)
    ring.fill(0)  # touch every page now, not one page fault every 512 ticks
    return ring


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
    scheduling: str = 'normal'  # the tick thread's: 'SCHED_FIFO <p>' or why not
    diag_ticks: int = 0  # ticks and overruns at the previous diagnostics
    diag_overruns: int = 0
    delays: int = 0  # loop delays measured
    jitter: np.ndarray = field(default_factory=_ring)  # wake-up lateness (ns)
    work: np.ndarray = field(default_factory=_ring)  # realtime tick: wake-up -> published (ns)
    gc_runs: int = 0  # collections run in the tick's slack
    gc_max_ns: int = 0  # longest of them
    memory_locked: bool = False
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

    def delay_us(self, last: int | None = None) -> dict:
        """Percentiles of the loop delay (us), of the ``last`` samples only if given."""
        return percentiles_us(_recent(self.delay, self.delays, last))

    def jitter_us(self, last: int | None = None) -> dict:
        """Percentiles of the realtime wake-up lateness (us)."""
        return percentiles_us(_recent(self.jitter, self.ticks, last))

    def work_us(self, last: int | None = None) -> dict:
        """Percentiles of the realtime tick's work, wake-up to published (us)."""
        return percentiles_us(_recent(self.work, self.ticks, last))

    def late_ticks(self, threshold_ns: int = 1_000_000, most: int = 20) -> list:
        """Return the last ticks (index from 1, lateness in us) woken over ``threshold_ns`` late.

        Where in a run the tail of the jitter lies (start-up, periodic, scattered).
        """
        n = min(self.ticks, RING)
        late = np.nonzero(self.jitter[:n] > threshold_ns)[0]
        base = self.ticks - n if self.ticks > RING else 0
        return [(int(base + i + 1), float(self.jitter[i]) / 1e3) for i in late[-most:]]

    def overruns_since_last(self) -> tuple[int, int]:
        """Ticks and overruns since the previous call (for the diagnostics period)."""
        ticks, overruns = self.ticks - self.diag_ticks, self.overruns - self.diag_overruns
        self.diag_ticks, self.diag_overruns = self.ticks, self.overruns
        return ticks, overruns


def _recent(ring: np.ndarray, count: int, last: int | None) -> np.ndarray:
    """Return the samples of a ring written ``count`` times: all kept, or the ``last``.

    The periodic diagnostics ask for the last ones: sorting the whole ring (up to 2^20
    samples) every second would hold the GIL for milliseconds and delay the tick.
    """
    n = min(count, RING)
    if last is None or last >= n:
        return ring[:n]
    end = count % RING
    if end >= last:
        return ring[end - last:end]
    return np.concatenate((ring[RING - (last - end):], ring[:end]))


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


class DeadlineClock:
    """Wait for absolute monotonic deadlines: sleep to ``spin_ns`` before, then spin."""

    def __init__(self, spin_ns: int):
        self.spin_ns = int(spin_ns)
        self.sleeper = AbsoluteSleeper()

    def until(self, deadline_ns: int) -> int:
        """Return time.monotonic_ns() at (or just after) ``deadline_ns``."""
        mono = time.monotonic_ns
        wake = deadline_ns - self.spin_ns
        if mono() < wake:
            self.sleeper.until(wake)
        now = mono()
        while now < deadline_ns:
            now = mono()
        return now


MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4


def lock_memory() -> str | None:
    """Lock the process in memory (mlockall, pages locked as touched); return why not.

    MCL_ONFAULT keeps the thread stacks and the arenas reserved by the middleware from
    being made resident all at once; the pages a tick uses were touched before it.
    Returns None when the pages are locked.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    except OSError as exc:
        return str(exc)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
        return None
    err = ctypes.get_errno()
    if err == 22 and libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:  # EINVAL: no ONFAULT
        return None
    return os.strerror(ctypes.get_errno() or err)


def freeze_heap() -> int:
    """Collect once, then move every live object out of the collector's sight.

    For event-driven loop nodes (rig_bridge, virtual_rig) that keep the automatic
    collector: a full collection then walks only what was allocated since, not the
    modules and models (measured in rig_bridge: 26-40 ms gen-2 pauses after configure,
    enough to trip a 20 ms stale limit). Returns the number of objects frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def _due_generation(threshold: tuple[int, int, int]) -> tuple[int | None, int]:
    """Return (the generation CPython's thresholds call for or None, the gen-0 count)."""
    c0, c1, c2 = gc.get_count()
    t0, t1, t2 = threshold
    if c0 < (t0 or 700):
        return None, c0
    return (2 if c2 >= (t2 or 10) else 1 if c1 >= (t1 or 10) else 0), c0


class YoungCollector:
    """The cyclic collector of an event-driven loop node: young generations only, when told.

    ``start`` switches the automatic collector off; ``collect`` (called where the node
    has time: after a rig tick, in the bridge's supervision timer) runs the generation
    CPython's thresholds would have chosen, except the full one: where a gen-2
    collection is due, the survivors of gen 1 join the frozen heap instead
    (``gc.freeze``). A full collection walks every object the run has made, and one
    in the executor thread also holds the tick thread off the GIL; 23 ms was measured
    in rig_bridge, but that was the collection of ``freeze_heap`` at configure. In the
    loop of a 25 s run the collector ran 0 times in virtual_rig and 4 times in the
    bridge: the 30-100 ms stalls of realtime rig runs here were the kernel's RT
    throttling (run.plan.rt_throttling_note), not the collector. This keeps a long run
    free of full collections. The cost: cyclic garbage that survived two collections
    stays until the node ends (objects freed by their reference count still go at once).
    """

    def __init__(self):
        self.threshold = gc.get_threshold()
        self.runs = 0
        self.freezes = 0
        self.max_ns = 0
        self._was_enabled = None

    def start(self) -> None:
        """Switch the automatic collector off (idempotent)."""
        if self._was_enabled is None:
            self._was_enabled = gc.isenabled()
        gc.disable()

    def stop(self) -> None:
        """Give the automatic collector back as it was."""
        if self._was_enabled:
            gc.enable()
        self._was_enabled = None

    def collect(self) -> None:
        """Collect the due young generation, if one is due."""
        gen, _ = _due_generation(self.threshold)
        if gen is None:
            return
        start = time.monotonic_ns()
        if gen == 2:
            gc.collect(1)
            gc.freeze()
            self.freezes += 1
        else:
            gc.collect(gen)
        self.runs += 1
        self.max_ns = max(self.max_ns, time.monotonic_ns() - start)

    def as_dict(self) -> dict:
        """Return the counts for a report."""
        return {'runs': self.runs, 'freezes': self.freezes, 'max_ms': self.max_ns / 1e6}


class SlackCollector:
    """Run the cyclic garbage collector between ticks, never inside one.

    With ``gc`` disabled the allocation counters still grow; ``collect`` runs the
    generation CPython's own thresholds would have chosen, but only when the time left
    before the next deadline is at least ``budget_ns``. A loop with no slack for
    ``force_after`` young objects collects anyway (bounded memory beats one late tick).
    """

    def __init__(self, stats: LoopStats, budget_ns: int = 300_000,
                 force_after: int = 100_000):
        self.stats = stats
        self.budget_ns = budget_ns
        self.force_after = force_after
        self.threshold = gc.get_threshold()

    def collect(self, slack_ns: int) -> None:
        """Collect if one is due and ``slack_ns`` allows it."""
        gen, c0 = _due_generation(self.threshold)
        if gen is None or (slack_ns < self.budget_ns and c0 < self.force_after):
            return
        start = time.monotonic_ns()
        gc.collect(gen)
        took = time.monotonic_ns() - start
        self.stats.gc_runs += 1
        if took > self.stats.gc_max_ns:
            self.stats.gc_max_ns = took


class RealtimeMemory:
    """Context of the tick thread: frozen heap, no automatic gc, locked pages."""

    def __init__(self, logger, lock: bool):
        self.logger = logger
        self.lock = lock
        self.locked = False
        self._was_enabled = gc.isenabled()

    def __enter__(self):
        if self.lock:
            why = lock_memory()
            self.locked = why is None
            if why is not None:
                self.logger.warning(f'mlockall refused ({why}); pages may be swapped out '
                                    'or reclaimed during the run')
        gc.collect()
        gc.freeze()
        gc.disable()
        return self

    def __exit__(self, *exc):
        if self._was_enabled:
            gc.enable()
        gc.unfreeze()
        return False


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
        f = node.advance_side(z, v, fa, node.wire[4] if node.wire is not None else None)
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

    def timing(self, last: int | None = None) -> dict:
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
        self._memory = None

    def prepare(self) -> None:
        """Before the t0 answer: freeze the heap, stop automatic gc, lock the pages.

        Done while the handshake waits, so that the first tick's clock can start at the
        t0 wire's arrival (see ``_loop``) and not after this set-up's tens of ms.
        """
        if self._memory is None:
            self._memory = RealtimeMemory(self.node.get_logger(), self.node.cfg.lock_memory)
            self.node.stats.memory_locked = self._memory.__enter__().locked

    def start(self, z: float, v: float) -> None:
        """Start the tick thread."""
        self.prepare()
        # The executor thread holds the GIL while it runs a callback; a tick waiting for
        # it is let in after the switch interval (5 ms by default, five ticks).
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.1 / self.node.cfg.rate_hz))
        self._thread = threading.Thread(target=self._run, name='tick', daemon=True)
        self._thread.start()

    def on_wire(self, t_ns: int, z: float, v: float) -> None:
        """Nothing: the tick thread reads the newest wire state itself."""

    def supervise(self, now: float) -> None:
        """Nothing: the tick thread runs the watchdog on simulated time."""

    def stop(self) -> None:
        """Stop the tick thread; the collector runs again."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._memory is not None:
            self._memory.__exit__(None, None, None)
            self._memory = None

    def flush(self) -> None:
        """Nothing: best-effort listeners acknowledge nothing."""

    def stale_text(self) -> str:
        """Diagnostics message while the watchdog is up."""
        return 'wire/excitation stale: ' + self.node.cfg.watchdog_action

    def timing(self, last: int | None = None) -> dict:
        """Tick figures of the report (percentiles of the ``last`` ticks if given)."""
        s = self.node.stats
        out = {'ticks': s.ticks, 'overruns': s.overruns,
                'overrun_rate': s.overruns / s.ticks if s.ticks else 0.0,
                'slips': s.slips, 'stale_ticks': s.stale_ticks,
                'closed_ticks': s.closed_ticks, 'first_late_tick': s.first_late_tick,
                'jitter_us': s.jitter_us(last), 'tick_work_us': s.work_us(last),
                'gc_runs': s.gc_runs, 'gc_max_us': s.gc_max_ns / 1e3,
                'memory_locked': s.memory_locked, 'spin_us': self.node.cfg.spin_us}
        if last is None:
            out['late_ticks'] = s.late_ticks()
        return out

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
                self.node.stats.scheduling = f'SCHED_FIFO {prio}'
            except (OSError, AttributeError) as exc:
                self.node.stats.scheduling = f'normal: SCHED_FIFO {prio} refused ({exc})'
                self.node.get_logger().warning(f'SCHED_FIFO {prio} refused ({exc}); '
                                               'ticking with normal scheduling')

    def _run(self) -> None:
        node, stats, cfg = self.node, self.node.stats, self.node.cfg
        self._priority()
        self._loop(node, stats, cfg)

    def _loop(self, node, stats: LoopStats, cfg) -> None:
        clock = DeadlineClock(int(cfg.spin_us * 1000))
        collector = SlackCollector(stats)
        mono = time.monotonic_ns
        rate = cfg.rate_hz
        period_ns = int(round(1e9 / rate))
        max_lag_ns = cfg.max_lag_ticks * period_ns
        jitter, work = stats.jitter, stats.work
        n_steps = node.n_steps
        # The clock starts when the t0 wire arrived: several pantographs answered at t0
        # by one catenary then tick in phase, whatever their start-up took.
        t0 = node.wire[3] if node.wire is not None else mono()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + step_ns(k, rate)
            woke = clock.until(deadline)
            i = stats.ticks % RING
            jitter[i] = woke - deadline
            f, fa = self._tick(k)
            node.n = k
            node.publish_force(k, f)
            node.publish_state(k, fa)
            stats.ticks += 1
            end = mono()
            work[i] = end - woke
            if end > deadline + period_ns:
                stats.overruns += 1
            if end - deadline > max_lag_ns:
                behind = (end - deadline) // period_ns
                stats.slips += 1
                t0 += behind * period_ns
                node.get_logger().warning(f'{behind} ticks behind schedule: dropped the '
                                          f'backlog (slip {stats.slips})',
                                          throttle_duration_sec=1.0)
            if n_steps is not None and k >= n_steps:
                node.complete()
                return
            collector.collect(deadline + period_ns - clock.spin_ns - mono())

    def _tick(self, k: int) -> tuple[float, float]:
        """Integrate t_k-1 -> t_k; return the contact force and the actuator force."""
        node, stats, cfg = self.node, self.node.stats, self.node.cfg
        t_ns, z, v, _, wires = node.wire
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
            return node.advance_side(z_use, v_use, fa, wires, hold=True), fa
        if node.stale:
            node.stale = False
            node.get_logger().info(f'wire/excitation fresh again at '
                                   f't={t_start / 1e9:.3f} s')
        z_use, v_use = z + v * max(age, 0.0), v
        return node.advance_side(z_use, v_use, fa, wires, age=max(age, 0.0)), fa


LOOPS = {'lockstep': LockstepLoop, 'realtime': RealtimeLoop}
