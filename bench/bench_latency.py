"""What this computer does to a 1 kHz deadline loop: a cyclictest in Python.

One thread wakes on absolute CLOCK_MONOTONIC deadlines every ``--period-us`` for
``--seconds`` (clock_nanosleep TIMER_ABSTIME, as the nodes' loops sleep) at SCHED_FIFO
``--priority`` (0: normal scheduling) and prints how late each wake-up was: p50, p99,
max and the number of wake-ups later than ``--gap-ms``, with the first of them. Run it
alone and beside ``panto run`` to qualify a rig PC: the rig's stale limit (20 ms in
config/rigs/virtual.yaml) must stay well above the max seen here. Not a test.

    python bench/bench_latency.py [--priority 20] [--seconds 10] [--period-us 1000]

Measured on the shared 2-core development VM (2026-12-12): at priority 20, the
highest on the machine, max 69 ms alone and 116 ms beside ``panto run --rig``, with
wake-ups coming about 2 ms apart for tens of milliseconds: the virtual CPU itself
stops, so no priority or code change in the nodes can hold a 20 ms stale limit there.
"""

import argparse
import ctypes
import ctypes.util
import os
import time


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


def set_fifo(priority: int) -> str:
    """Run this process at SCHED_FIFO ``priority`` (0: leave it); say how it runs."""
    if priority <= 0:
        return 'normal scheduling'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f'normal scheduling (SCHED_FIFO refused: {exc})'
    return f'SCHED_FIFO {priority}'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--priority', type=int, default=20)
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--period-us', type=float, default=1000.0)
    ap.add_argument('--gap-ms', type=float, default=5.0)
    args = ap.parse_args()
    how = set_fifo(args.priority)
    libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    sleep = libc.clock_nanosleep
    period = int(args.period_us * 1e3)
    n = int(args.seconds * 1e9 / period)
    late = [0] * n
    gaps = []
    t0 = time.monotonic_ns()
    for k in range(n):
        deadline = t0 + (k + 1) * period
        ts = _Timespec(deadline // 1_000_000_000, deadline % 1_000_000_000)
        while sleep(1, 1, ctypes.byref(ts), None) == 4:  # EINTR
            pass
        lateness = time.monotonic_ns() - deadline
        late[k] = lateness
        if lateness > args.gap_ms * 1e6:
            gaps.append(((deadline - t0) / 1e9, lateness / 1e6))
    late.sort()
    print(f'{how}, {n} wake-ups every {args.period_us:g} us over {args.seconds:g} s: '
          f'late p50 {late[n // 2] / 1e3:.0f} us, p99 {late[int(n * 0.99)] / 1e3:.0f} us, '
          f'max {late[-1] / 1e6:.1f} ms; {len(gaps)} later than {args.gap_ms:g} ms')
    for t, ms in gaps[:10]:
        print(f'  at {t:8.3f} s: {ms:.1f} ms late')


if __name__ == '__main__':
    main()
