"""Cost of the overlap line's catenary step against the FE line's, in a batch run.

Runs the EN 50318 pantograph at ``--speed`` over the shipped ``en50318_overlap`` line
(two 10-span sections, 3-span overlaps) and, for comparison, the fixed 10-span
``en50318_reference`` line and its moving window (``line.repeat``), and prints
percentiles of the line's step alone (``CatenarySide.advance`` / ``advance_wires``,
thread CPU time and wall time, us) in the open spans and in the overlaps (where two
sections are stepped). Hold the realtime lock and run bench/bench_latency.py in the same
minute when quoting these numbers. Not a test.

    flock /tmp/panto_realtime.lock python bench/bench_overlap.py [--speed 300]
"""

import argparse
import time

import numpy as np

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.catenary.fem import one_blas_thread
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import CatenarySide, PantographSide


def run(line, panto, speed, distance, x0):
    """Step the partitioned loop; return (positions, wall us, cpu us) of the line steps."""
    dt = 1e-3
    panto.set_speed(speed)
    side = PantographSide(panto, PenaltyContact(), dt)
    cat = CatenarySide(line, speed, dt, x0)
    f0 = side.initial_force(0.0)
    wired = getattr(line, 'wire_slots', 1) > 1
    if wired:
        wires = cat.start_wires(f0)
        side.start_wires(wires)
    else:
        side.start(*cat.start(f0))
        wire = line.wire()
    n = int(round(distance / (speed * dt)))
    xs, wall, cpu = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        if wired:
            fw = side.advance_wires(wires)
            t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
            wires = cat.advance_wires(fw)
        else:
            f = side.advance(*wire)
            t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
            wire = cat.advance(f)
        cpu[i] = (time.thread_time_ns() - c0) / 1e3
        wall[i] = (time.perf_counter_ns() - t0) / 1e3
        xs[i] = cat.position
    return xs, wall, cpu


def pct(a):
    """Return 'p50 / p99 / max' of ``a`` (us)."""
    return f'{np.percentile(a, 50):6.0f} / {np.percentile(a, 99):6.0f} / {a.max():7.0f}'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--speed', type=float, default=300.0, help='km/h (default 300)')
    ap.add_argument('--distance', type=float, default=500.0, help='m (default 500)')
    args = ap.parse_args()
    v = args.speed / 3.6
    panto = load_pantograph('en50318_reference')
    print(f'catenary step at {args.speed:g} km/h, us: p50 / p99 / max (wall; thread CPU)')
    with one_blas_thread():
        line = load_catenary('en50318_overlap')
        xs, wall, cpu = run(line, panto, v, args.distance, 300.0)
        inside = np.zeros(xs.size, dtype=bool)
        for a, b in line.overlaps(float(xs.min()), float(xs.max())):
            inside |= (xs >= a) & (xs <= b)
        for name, m in (('overlap line, open spans', ~inside),
                        ('overlap line, in overlaps', inside)):
            print(f'  {name:34s} {pct(wall[m])};  {pct(cpu[m])}  ({m.sum()} steps)')
        ref = load_catenary('en50318_reference')
        _, wall, cpu = run(ref, panto, v, min(args.distance, 280.0), 30.0)
        print(f'  {"en50318_reference (10 spans)":34s} {pct(wall)};  {pct(cpu)}')
        win = load_catenary('en50318_reference', {'line.repeat': True})
        _, wall, cpu = run(win, panto, v, args.distance, 300.0)
        print(f'  {"en50318_reference, moving window":34s} {pct(wall)};  {pct(cpu)}')


if __name__ == '__main__':
    main()
