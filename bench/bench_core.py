"""Benchmark of the physics core: one 1 ms tick, and the batch simulator's speed.

Prints figures; asserts nothing. Targets (issue 2): median tick <= 20 us (50x headroom
in a 1 kHz loop), and ``panto simulate`` with en50318_reference at 300 km/h over the
10 spans of the simple line at >= 100x real time.

Then the per-step cost of that ``simulate()`` by stage (issue 19), so that a regression
names its stage: the pantograph tick (``stepper.step_force``, the exact update), the
contact (the two evaluations of the contact law and the head read-out in that tick,
at the start and at the end), the line step (``CatenarySide.advance``),
the statistics (the 20 Hz quality report, per step of the run) and the bookkeeping
(``simulate()``'s own loop: the rest of its best run's time per step). The stages are
timed in a replay of simulate()'s one-pantograph loop, each stage's median less the
timer's own cost; a streamed run (``record=False``, the CLI without a CSV) is given too.

Run: python bench/bench_core.py
"""

import os
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from panto_ros.config import load_catenary, load_pantograph  # noqa: E402
from panto_ros.physics.contact import PenaltyContact  # noqa: E402
from panto_ros.physics.simulation import CatenarySide, PantographSide, simulate  # noqa: E402


def tick_cost(name: str, exact: bool, n: int = 20_000):
    panto = load_pantograph(name)
    side = PantographSide(panto, PenaltyContact(), 1e-3, 4, exact=exact)
    line = CatenarySide(load_catenary('simple'), 300 / 3.6, 1e-3)
    z, v = line.start(side.initial_force())
    side.start(z, v)
    cost = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        if line.finished(590.0):
            z, v = line.start(side.initial_force())
            side.start(z, v)
        t0 = clock()
        f = side.advance(z, v)
        z, v = line.advance(f)
        cost[i] = clock() - t0
    return np.median(cost) / 1e3, np.percentile(cost, 99) / 1e3


def stage_costs(name: str = 'en50318_reference', repeats: int = 7) -> dict:
    """Per-step cost (us) of simulate()'s stages on the simple line at 300 km/h."""
    speed, dt = 300 / 3.6, 1e-3
    panto = load_pantograph(name)
    cat = load_catenary('simple')
    clock = time.perf_counter_ns
    walls, walls_streamed = [], []
    for _ in range(repeats):
        t0 = clock()
        r = simulate(panto, cat, speed=speed)
        walls.append(clock() - t0)
        t0 = clock()
        simulate(panto, cat, speed=speed, record=False, filter_hz=20.0)
        walls_streamed.append(clock() - t0)
    n = r.time.size
    t0 = clock()
    r.quality(filter_hz=20.0)
    stats = (clock() - t0) / n
    # The replay: simulate()'s one-pantograph loop with a clock between the stages.
    panto.set_speed(speed)
    side = PantographSide(panto, PenaltyContact(), dt)
    line = CatenarySide(cat, speed, dt)
    zw, vw = line.start(side.initial_force(0.0))
    side.start(zw, vw)
    stepper = side.stepper
    cost = np.empty((n, 4))
    for i in range(n):
        t0 = clock()
        x, f = stepper.step_force(side.t, side.x, zw, vw, 0.0)
        t1 = clock()
        side.x = x
        side.t += dt
        # Not used: one evaluation of the contact law as the tick makes it (twice).
        stepper.contact_force(x, zw + vw * dt, vw)
        t2 = clock()
        zw, vw = line.advance(f)
        t3 = clock()
        cost[i] = (t1 - t0, t2 - t1, t3 - t2)
    overhead = np.median(np.diff([clock() for _ in range(1001)]))
    med = np.maximum(np.median(cost, axis=0) - overhead, 0.0)
    total = min(walls) / n
    out = {'pantograph tick': med[0] - 2 * med[1], 'contact': 2 * med[1], 'line step': med[2],
           'statistics': stats}
    out['bookkeeping'] = total - med[0] - med[2]
    out = {k: v / 1e3 for k, v in out.items()}
    out['total'] = total / 1e3
    out['streamed total'] = min(walls_streamed) / n / 1e3
    return out


def main():
    print('one 1 ms tick: pantograph + penalty contact + simple catenary')
    for name in ('en50318_reference', 'dsa380_three_mass'):
        for exact in (True, False):
            med, p99 = tick_cost(name, exact)
            kind = 'exact linear' if exact else 'RK4 x4 sub-steps'
            print(f'  {name:20s} {kind:18s} median {med:7.2f} us   p99 {p99:7.2f} us   '
                  f'(target median <= 20 us)')
    panto = load_pantograph('en50318_reference')
    for label in ('first run (imports, set-up)', 'steady state'):
        t0 = time.perf_counter()
        r = simulate(panto, load_catenary('simple'), speed=300 / 3.6)
        wall = time.perf_counter() - t0
        print(f'panto simulate en50318_reference, 300 km/h, 10 x 60 m, {label}: '
              f'{r.time[-1]:.2f} s simulated in {wall:.3f} s = {r.time[-1] / wall:.0f}x '
              f'real time (target >= 100x)')
    c = stage_costs()
    print(f'simulate() per step by stage (en50318_reference, simple line, 300 km/h): '
          f"{c['total']:.2f} us a step = {1e3 / c['total']:.0f}x real time "
          '(best of 7 runs); streamed (record=False, 20 Hz report on the way) '
          f"{c['streamed total']:.2f} us")
    for k in ('pantograph tick', 'contact', 'line step', 'bookkeeping', 'statistics'):
        print(f'  {k:16s} {c[k]:6.2f} us')


if __name__ == '__main__':
    main()
