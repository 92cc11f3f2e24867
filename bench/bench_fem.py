"""Benchmark and studies of the finite-element catenary on the EN 50318 reference case.

Default: the full model (10 spans, monolithic pantograph and contact, Newmark) at
300 km/h over the whole line, at the converged mesh and step; prints wall time against
simulated time and peak memory. ``--convergence`` prints the mesh and step study,
``--partitioned`` the partitioned (node interface) path against the monolithic one.
``--window`` compares the moving window (window.py) with the fixed line: the catenary
step alone, timed step by step as the catenary node calls it (CatenarySide.advance,
p50/p99/max), the EN 50318 quantities of both, the reflection against an 80-span line
over 2160 m (long enough for the window's front-end reflection to reach the pantograph
and settle, and for no anchor reflection to come back: about 2 minutes per speed), and
the memory of a long streamed run. ``--reflection 250`` runs only the reflection at
that speed. ``--stages`` times the window step (``CatenarySide.advance`` on the endless
line from 1200 m, both ends open) by stage: the window move, the predictor (its mass
product and banded solve), the dropper/contact solve, the Newmark update and the wire
read-out, each wrapped with a clock in sequence, and the banded solve alone.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/bench_fem.py [--convergence] [--window]
"""

import argparse
import os
import resource
from statistics import median
import time
import tracemalloc

from threadpoolctl import threadpool_limits

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.simulation import simulate
from panto_ros.physics.simulation import simulate_monolithic as run_coupled
from panto_ros.validation.en50318 import RANGES, statistics


def full_run(h: float, dt: float, speed_kmh: float = 300.0, repeats: int = 3) -> dict:
    cat = load_catenary('en50318_reference', {'mesh.element_length': h})
    panto = load_pantograph('en50318_reference')
    x1 = cat.length - 1.0
    walls, cpus = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        c = time.process_time()
        hist = run_coupled(cat, panto, speed=speed_kmh / 3.6, dt=dt, x0=0.0, x1=x1)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    # Medians: the machine is shared, so neither the best nor the worst run is typical.
    best = median(walls)
    cpu = median(cpus)
    tracemalloc.start()
    run_coupled(cat, panto, speed=speed_kmh / 3.6, dt=dt, x0=0.0, x1=x1)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    sim = float(hist['time'][-1])
    return {'h': h, 'dt': dt, 'ndof': cat.ndof, 'steps': hist['time'].size, 'wall': best,
            'sim': sim, 'ratio': sim / best, 'us_per_step': best / hist['time'].size * 1e6,
            'cpu': cpu, 'cpu_ratio': sim / cpu, 'cpu_us_per_step': cpu / hist['time'].size * 1e6,
            'peak_traced_mb': peak / 2 ** 20}


def quantities(h: float, dt: float, speed: int) -> dict:
    from panto_ros.validation.en50318 import simulate as sim
    cat, hist = sim(speed, dt=dt, overrides={'mesh.element_length': h})
    return statistics(cat, hist)


def step_costs(cat, speed_kmh: float = 300.0, distance: float = 420.0, offsets=None,
               x0: float = 0.0):
    """Per-step cost (us) of the catenary half alone, fed the forces of a coupled run."""
    import numpy as np

    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.simulation import CatenarySide, PantographSide
    dt = 1e-3
    panto = load_pantograph('en50318_reference')
    panto.set_speed(speed_kmh / 3.6)
    n_p = 1 if offsets is None else len(offsets)
    sides = [PantographSide(panto, PenaltyContact(), dt) for _ in range(n_p)]
    x0 = x0 if offsets is None else x0 - min(offsets)
    line = CatenarySide(cat, speed_kmh / 3.6, dt, x0, offsets)
    f0 = [s.initial_force(0.0) for s in sides]
    wires = [line.start(f0[0])] if n_p == 1 else line.start_multi(f0)
    for s, (z, v) in zip(sides, wires):
        s.start(z, v)
    n = int(round(distance / (speed_kmh / 3.6 * dt)))
    cost = np.empty(n)
    cpu = np.empty(n)
    clock, tclock = time.perf_counter_ns, time.thread_time_ns
    for i in range(n):
        forces = [s.advance(z, v) for s, (z, v) in zip(sides, wires)]
        c = tclock()
        t = clock()
        wires = [line.advance(forces[0])] if n_p == 1 else line.advance_multi(forces)
        cost[i] = clock() - t
        cpu[i] = tclock() - c
    cost /= 1e3
    cpu /= 1e3
    # Wall time includes preemption by the other processes of a shared machine; the
    # thread CPU time is the step's own cost (what a core reserved for it would see).
    return {'p50': float(np.percentile(cost, 50)), 'p99': float(np.percentile(cost, 99)),
            'max': float(cost.max()), 'mean': float(cost.mean()), 'steps': n,
            'cpu_p50': float(np.percentile(cpu, 50)), 'cpu_p99': float(np.percentile(cpu, 99)),
            'cpu_max': float(cpu.max())}


#: A window with room to move over the 10-span line: one layer span, no tail (8 spans).
SHORT_WINDOW = {'window.moving': True, 'window.absorber_spans': 1, 'window.tail_spans': 0}

#: The window's boundaries compared by ``reflection``.
BOUNDARIES = (('default (4 layer spans + 6 coarse tail spans of 2.2 m)', {}),
              ('no tail (4 layer spans, the boundary before)', {'window.tail_spans': 0}),
              ('dashpots only', {'window.absorber_spans': 0, 'window.tail_spans': 0}))


def reflection(panto, speed: int, x0: float = 1200.0, distance: float = 2160.0,
               spans: int = 80) -> None:
    """Print the endless window's contact force against a fixed line, pointwise.

    The fixed line is long enough that neither anchor's reflection reaches the
    pantograph during the run: the wave sent ahead at the start returns after
    2 D / (c + v) (D = 3600 m to the far anchor: 35-41 s), the one sent back after
    2 x0 / (c - v) (> 36 s), against a run of at most 39 s (200 km/h). The run is long
    enough for the window's own front-end reflection, which needs
    D_f (1 / (c - v) + 1 / (c + v)) with D_f the front end's distance ahead (480 m
    without a tail: 11.7 s at 250 km/h, 14.8 s at 300 km/h), to arrive and settle.
    """
    import numpy as np
    from scipy.signal import butter, filtfilt

    long = load_catenary('en50318_reference', {'spans.number': spans})
    r0 = simulate(panto, long, speed=speed / 3.6, x0=x0, distance=distance)
    sel = r0.position >= x0 + 60.0
    b, a = butter(4, 20.0 / 500.0)
    f0 = {'raw': r0.force, '20 Hz': filtfilt(b, a, r0.force)}
    for label, ov in BOUNDARIES:
        cat = load_catenary('en50318_reference', dict({'line.repeat': True}, **ov))
        r1 = simulate(panto, cat, speed=speed / 3.6, x0=x0, distance=distance)
        f1 = {'raw': r1.force, '20 Hz': filtfilt(b, a, r1.force)}
        parts = []
        for k in ('raw', '20 Hz'):
            s0, m0 = f0[k][sel].std(ddof=1), f0[k][sel].mean()
            d = np.abs(f1[k] - f0[k])[sel]
            parts.append(f'{k}: max |dF| {d.max():.2f} N = {100 * d.max() / s0:.1f} % of s '
                         f'({s0:.2f} N), rms {np.sqrt(np.mean(d ** 2)):.3f} N, s '
                         f'{100 * (f1[k][sel].std(ddof=1) / s0 - 1):+.3f} %, Fm '
                         f'{100 * (f1[k][sel].mean() / m0 - 1):+.4f} %')
        print(f'reflection {speed} km/h, {label} ({cat.W} spans, {cat.fe.ndof} dofs), over '
              f'{distance:.0f} m from {x0:.0f} m: ' + '; '.join(parts), flush=True)


def window_study() -> None:
    from panto_ros.physics.simulation import simulate, simulate_monolithic
    print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores '
          '(shared machine: figures are pessimistic)', flush=True)
    panto = load_pantograph('en50318_reference')
    # 1. Cost of the catenary step alone, 300 km/h, 0.5 m mesh.
    # Endless lines from 1200 m, where the window moves (both ends open) from the start,
    # and once from 0, where it holds the anchor (no rear tail) up to 720 m.
    endless = {'line.repeat': True}
    cases = [('fixed 10-span line', {}, None, 0.0),
             ('8-span window (1 layer span) on the 10-span line', SHORT_WINDOW, None, 0.0),
             ('moving window, endless line, no tail (the 14-span window before the tails)',
              dict(endless, **{'window.tail_spans': 0}), None, 1200.0),
             ('moving window, endless line (default: 6 coarse tail spans each end)',
              endless, None, 1200.0),
             ("the same, anchored at 0 (an endless line's first 720 m)", endless, None, 0.0),
             ('moving window, endless line, 2 pantographs 200 m apart', endless,
              [0.0, -200.0], 1200.0)]
    for label, ov, offsets, x0 in cases:
        cat = load_catenary('en50318_reference', ov)
        c = step_costs(cat, offsets=offsets, x0=x0)
        ndof = cat.fe.ndof if hasattr(cat, 'fe') else cat.ndof
        print(f'step cost, {label} from {x0:g} m: {ndof} dofs, {c["steps"]} steps; wall p50 '
              f'{c["p50"]:.0f} us, p99 {c["p99"]:.0f} us, max {c["max"]:.0f} us; thread CPU p50 '
              f'{c["cpu_p50"]:.0f} us, p99 {c["cpu_p99"]:.0f} us, max {c["cpu_max"]:.0f} us',
              flush=True)
    # 2. EN 50318 quantities, moving against fixed (monolithic, as panto validate).
    for speed in (250, 300):
        fixed = load_catenary('en50318_reference')
        ref = statistics(fixed, simulate_monolithic(fixed, panto, speed=speed / 3.6,
                                                    dt=1e-3, x0=0.0, x1=420.0))
        for label, ov in (('8-span window moving over the 10-span line', SHORT_WINDOW),
                          ('endless line', {'line.repeat': True})):
            cat = load_catenary('en50318_reference', ov)
            # Over the reference window (an endless line evaluates to the run's end).
            q = statistics(fixed, simulate_monolithic(cat, panto, speed=speed / 3.6,
                                                      dt=1e-3, x0=0.0, x1=420.0))
            ok = all(RANGES[speed][k][0] <= q[k] <= RANGES[speed][k][1] for k in RANGES[speed])
            print(f'EN 50318 {speed} km/h, {label}: Fm {q["fm"]:.3f} N '
                  f'({100 * (q["fm"] / ref["fm"] - 1):+.4f} % of fixed {ref["fm"]:.3f}), '
                  f's {q["s"]:.3f} N ({100 * (q["s"] / ref["s"] - 1):+.4f} % of '
                  f'{ref["s"]:.3f}); largest relative difference of the 8 rows '
                  f'{max(abs(q[k] - ref[k]) / max(abs(ref[k]), 1e-9) for k in ref):.1e}; '
                  f'all 8 rows in range: {ok}', flush=True)
    # 3. Reflection against a fixed line long enough that nothing comes back.
    for speed in (200, 250, 300):
        reflection(panto, speed)
    # 4. Memory of a long streamed run (the CLI streams when it writes no CSV), after
    # the model is built: the memory the run itself takes must not grow with distance.
    cat = load_catenary('en50318_reference', {'line.repeat': True})
    simulate(panto, cat, speed=300 / 3.6, distance=100.0, record=False)
    for km in (1, 4):
        tracemalloc.start()
        t = time.perf_counter()
        r = simulate(panto, cat, speed=300 / 3.6, distance=km * 1000.0, record=False)
        wall = time.perf_counter() - t
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f'streamed FE run {km} km at 300 km/h: {wall:.1f} s wall, peak traced '
              f'{peak / 2 ** 20:.1f} MiB, max RSS {rss:.0f} MiB, Fm {r.streamed.fm:.2f} s '
              f'{r.streamed.s:.2f}', flush=True)


def window_stages(n: int = 5000) -> None:
    """Print the FE window step's cost by stage (us, wall and the whole step's CPU)."""
    import numpy as np
    from scipy.linalg import lapack

    from panto_ros.physics.catenary.fem import FemCatenary
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.simulation import CatenarySide, PantographSide
    dt, speed = 1e-3, 300 / 3.6
    cat = load_catenary('en50318_reference', {'line.repeat': True})
    panto = load_pantograph('en50318_reference')
    panto.set_speed(speed)
    side = PantographSide(panto, PenaltyContact(), dt)
    line = CatenarySide(cat, speed, dt, 1200.0)
    z, v = line.start(side.initial_force(0.0))
    side.start(z, v)
    clock = time.perf_counter_ns
    names = ('_move', '_predict', '_mass_product', '_solve', '_newmark_update', '_element',
             '_wire_at')
    acc = {k: [] for k in names}

    def wrap(obj, name, f):
        def timed(*a, **k):
            t = clock()
            r = f(*a, **k)
            acc[name].append(clock() - t)
            return r
        setattr(obj, name, timed)

    for m in cat._models.values():
        for name in names[1:]:
            wrap(m, name, getattr(FemCatenary, name).__get__(m))
    wrap(cat, '_move', cat._move)
    wall, cpu = np.empty(n), np.empty(n)
    for i in range(n):
        f = side.advance(z, v)
        c = time.thread_time_ns()
        t = clock()
        z, v = line.advance(f)
        wall[i] = clock() - t
        cpu[i] = time.thread_time_ns() - c
    m = cat.model
    print(f'FE window step, endless line from 1200 m, 300 km/h: {m.ndof} dofs, '
          f'{m.n_droppers} droppers, {n} steps, {cat.shifts} span moves; wall p50 '
          f'{np.median(wall) / 1e3:.0f} us, p99 {np.percentile(wall, 99) / 1e3:.0f} us; '
          f'thread CPU p50 {np.median(cpu) / 1e3:.0f} us, p99 '
          f'{np.percentile(cpu, 99) / 1e3:.0f} us', flush=True)
    for name in names:
        a = np.asarray(acc[name]) / 1e3
        if not a.size:   # not called (the compiled predictor forms M y itself)
            continue
        print(f'  {name:16s} p50 {np.median(a):7.1f} us  p99 {np.percentile(a, 99):7.1f} us  '
              f'mean {a.mean():7.1f} us', flush=True)
    fac = m.factor(dt)
    rhs = np.random.default_rng(0).standard_normal(m.ndof)
    ts = []
    for _ in range(2000):
        b = rhs.copy()
        t = clock()
        lapack.dpbtrs(fac.chol, b, lower=0, overwrite_b=1)
        ts.append(clock() - t)
    print(f'  banded solve alone (dpbtrs, band {fac.chol.shape[0] - 1}): p50 '
          f'{np.median(ts) / 1e3:.1f} us', flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--convergence', action='store_true')
    ap.add_argument('--partitioned', action='store_true')
    ap.add_argument('--quick', action='store_true', help='one repeat only')
    ap.add_argument('--window', action='store_true',
                    help='only the moving window against the fixed line')
    ap.add_argument('--stages', action='store_true',
                    help="only the window step's cost by stage")
    ap.add_argument('--reflection', type=int, metavar='KMH',
                    help="only the window's reflection at this speed (km/h)")
    args = ap.parse_args()
    if args.reflection:
        with threadpool_limits(1):
            print(f'load average {os.getloadavg()[0]:.2f}', flush=True)
            reflection(load_pantograph('en50318_reference'), args.reflection)
        return
    if args.stages:
        with threadpool_limits(1):
            window_stages()
        return
    if args.window:
        with threadpool_limits(1):
            window_study()
        return
    with threadpool_limits(1):
        print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
        for h, dt in ((1.0, 1e-3), (0.5, 1e-3), (1.0, 2e-3)):
            r = full_run(h, dt, repeats=1 if args.quick else 3)
            print(f"full model 300 km/h, 10 spans, h {h:g} m, dt {dt * 1e3:g} ms: "
                  f"{r['ndof']} dofs, {r['steps']} steps, wall {r['wall']:.2f} s for "
                  f"{r['sim']:.2f} s simulated = {r['ratio']:.1f}x faster than real time "
                  f"({r['us_per_step']:.0f} us/step); CPU {r['cpu']:.2f} s = "
                  f"{r['cpu_ratio']:.1f}x ({r['cpu_us_per_step']:.0f} us/step); "
                  f"peak traced memory "
                  f"{r['peak_traced_mb']:.1f} MiB", flush=True)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f'peak resident set of this process: {rss:.0f} MiB')
        if args.convergence:
            keys = list(RANGES[300])
            print('speed h_m dt_ms ' + ' '.join(keys))
            for speed in (250, 300):
                for h, dt in ((1.0, 1e-3), (0.5, 1e-3), (0.25, 1e-3), (0.5, 0.5e-3),
                              (0.5, 0.25e-3), (0.5, 2e-3)):
                    q = quantities(h, dt, speed)
                    print(f'{speed} {h:g} {dt * 1e3:g} ' + ' '.join(f'{q[k]:.2f}' for k in keys),
                          flush=True)
        if args.partitioned:
            panto = load_pantograph('en50318_reference')
            for speed in (250, 300):
                for coupling in ('force', 'head'):
                    for dt in (1e-3, 2e-3, 4e-3):
                        cat = load_catenary('en50318_reference', {'coupling': coupling})
                        r = simulate(panto, cat, speed=speed / 3.6, distance=420.0, dt=dt)
                        rep = r.quality(filter_hz=20.0)
                        print(f'partitioned {coupling} {speed} km/h dt {dt * 1e3:g} ms: '
                              f'Fm {rep.fm:.2f} s {rep.s:.2f} max {rep.max:.1f} '
                              f'min {rep.min:.1f}', flush=True)


if __name__ == '__main__':
    main()
