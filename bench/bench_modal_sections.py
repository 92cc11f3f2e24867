"""The modal window on a line of sections: start-up cost, tick cost, and against the FE.

The line: the EN 50318 reference line (config/catenaries/en50318_modal_window.yaml)
made endless as two alternating sections, A of 60 m spans and B of 50 m spans with the
same droppers at the same span fractions (the FE section line of
test/physics/catenary/test_sections.py), ``SPANS`` spans each. The 6-span modal window
needs one set of modes per start over the 2 * SPANS spans of the sequence; all are
built before the first tick. Prints the build time and the memory kept, the tick cost
(the partitioned loop of the nodes, as bench_realtime_catenary.py) on the line of
sections and on the line of one section, and Fm and s (20 Hz) against the FE moving
window (MovingWindowFem) of the same sections over a run crossing several section
boundaries, with the EN 50318 reference pantograph.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/bench_modal_sections.py [SPANS] [--quick]

``--quick``: only the start-up and the comparison at 300 km/h (no tick timing).
"""

import os
import sys
import time
import tracemalloc

import numpy as np
from threadpoolctl import threadpool_limits

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics import quality
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import CatenarySide, PantographSide, simulate

REF_DROPPERS = [5.0, 10.5, 17.0, 23.5, 30.0, 36.5, 43.0, 49.5, 55.0]


def line(spans: int) -> dict:
    """Return the overrides: sections A (60 m spans), B (50 m spans), ``spans`` each."""
    b = {'name': 'B', 'spans': {'number': spans, 'length': 50.0},
         'droppers': {'positions': [p * 50.0 / 60.0 for p in REF_DROPPERS]}}
    return {'line': {'repeat': True,
                     'sections': [{'name': 'A', 'spans': {'number': spans}}, b]}}


def ticks(cat, panto, speed_kmh, distance, dt=1e-3):
    """Run the partitioned loop; return the catenary ticks' wall and thread-CPU time (us).

    And whether the window moved in each tick.
    """
    ps = PantographSide(panto, PenaltyContact(), dt)
    side = CatenarySide(cat, speed_kmh / 3.6, dt)
    zw, vw = side.start(ps.initial_force(0.0))
    ps.start(zw, vw)
    n = int(round(distance / (speed_kmh / 3.6 * dt)))
    wall, cpu, moved = np.empty(n), np.empty(n), np.zeros(n, dtype=bool)
    for i in range(n):
        f = ps.advance(zw, vw)
        shifts = cat.shifts
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        zw, vw = side.advance(f)
        wall[i] = (time.perf_counter_ns() - t0) * 1e-3
        cpu[i] = (time.thread_time_ns() - c0) * 1e-3
        moved[i] = cat.shifts != shifts
    return wall, cpu, moved


def main() -> None:
    args = [a for a in sys.argv[1:] if a != '--quick']
    quick = '--quick' in sys.argv[1:]
    spans = int(args[0]) if args else 2
    period = spans * 110.0
    with threadpool_limits(1):
        print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; sections '
              f'of {spans} spans (period {period:g} m)', flush=True)
        tracemalloc.start()
        t = time.perf_counter()
        cat = load_catenary('en50318_modal_window', line(spans))
        cat.prepare(1e-3)
        build = time.perf_counter() - t
        kept, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f'modal window of sections: {cat.n_compositions} compositions, '
              f'{len(cat._ops)} shift operators, built in {build:.1f} s '
              f'({build / cat.n_compositions:.1f} s each); memory kept {kept / 2**20:.0f} MiB, '
              f'peak {peak / 2**20:.0f} MiB', flush=True)
        panto = load_pantograph('en50318_reference')
        dist = 4 * period + 240.0
        lines = []
        if not quick:
            t = time.perf_counter()
            one = load_catenary('en50318_modal_window', {'line.repeat': True})
            one.prepare(1e-3)
            print(f'modal window of one section: built in {time.perf_counter() - t:.1f} s',
                  flush=True)
            lines = [('sections', cat), ('one section', one)]
        for name, c in lines:
            tk, cpu, moved = ticks(c, panto, 300, dist)
            print(f'ticks on {name} at 300 km/h: wall median {np.median(tk):.0f} us, p99 '
                  f'{np.percentile(tk, 99):.0f} us, max {tk.max():.0f} us; thread CPU median '
                  f'{np.median(cpu):.0f} us, p99 {np.percentile(cpu, 99):.0f} us; the '
                  f'{moved.sum()} ticks with a window move: CPU median '
                  f'{np.median(cpu[moved]):.0f} us, max {cpu[moved].max():.0f} us '
                  f'({tk.size} ticks)', flush=True)
        fe = load_catenary('en50318_reference', line(spans))
        # From one period in (past the start-up at rest) to the end: >= 3 boundaries.
        win = (period, dist - 60.0)
        for speed in (300,) if quick else (250, 300):
            reps = []
            for c in (cat, fe):
                r = simulate(panto, c, speed=speed / 3.6, x0=0.0, distance=dist)
                reps.append(quality.compute(r.force, r.position, time=r.time,
                                            filter_hz=20.0, window=win))
            m, f = reps
            print(f'{speed} km/h over {win[0]:g}-{win[1]:g} m: Fm {m.fm:.2f} N vs FE window '
                  f'{f.fm:.2f} N ({100 * (m.fm / f.fm - 1):+.2f} %), s {m.s:.2f} N vs '
                  f'{f.s:.2f} N ({100 * (m.s / f.s - 1):+.2f} %); max {m.max:.1f} vs '
                  f'{f.max:.1f} N', flush=True)


if __name__ == '__main__':
    main()
