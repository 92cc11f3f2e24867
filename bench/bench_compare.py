"""Benchmark a git revision against the working tree, side by side: the regression guard.

    python bench/bench_compare.py REV [--rounds 3] [--keep DIR]

Builds REV in a temporary venv (``git archive`` of REV, ``python -m venv`` whose
site-packages reach this venv's through a .pth file, then ``pip install --no-deps``:
only the build backend comes from the package index, or pip's cache) and measures, in
a fresh process per measurement, alternately with REV and with the working tree
(``PYTHONPATH`` = this checkout), in ABBA order so that a busy minute of a shared
machine hits both:

- ``simulate``: bench_core's ``panto simulate`` (en50318_reference on the simple line at
  300 km/h, 600 m), x real time, the best of 7 runs in the process (the least
  disturbed by the other processes of a shared machine);
- ``tick``: bench_core's one exact tick on the simple line (median us);
- ``fem``: bench_fem --quick's full model at 0.5 m and 1 ms (monolithic, 10 spans,
  us per step, CPU time of the process);
- ``window``: the FE window step, ``CatenarySide.advance`` on en50318_reference with
  ``line.repeat`` from 1200 m (both ends open), 5000 steps fed the forces of a
  pantograph: p50 and p99 of the wall time and of the thread's CPU time (us). A
  revision without the endless line prints n/a.

Prints each figure per round and the ratio REV / working tree of the medians over the
rounds (> 1: the working tree is faster; for x real time the inverse, so that > 1
always means the working tree is faster). Hold the realtime lock while it runs and
quote bench_latency.py from the same minute. Not a test.
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap

ROOT = Path(__file__).resolve().parent.parent

#: The measurements, run in a fresh interpreter; public API only, so that old revisions
#: run them too.
WORKER = textwrap.dedent("""
    import json, os, sys, time
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    import numpy as np
    from threadpoolctl import threadpool_limits
    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.simulation import CatenarySide, PantographSide, simulate

    def m_simulate():
        panto = load_pantograph('en50318_reference')
        simulate(panto, load_catenary('simple'), speed=300 / 3.6)
        ratios = []
        for _ in range(7):
            t0 = time.perf_counter()
            r = simulate(panto, load_catenary('simple'), speed=300 / 3.6)
            ratios.append(r.time[-1] / (time.perf_counter() - t0))
        return {'x_real_time': float(max(ratios))}

    def m_tick(n=20000):
        panto = load_pantograph('en50318_reference')
        side = PantographSide(panto, PenaltyContact(), 1e-3, 4, exact=True)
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
        return {'tick_us': float(np.median(cost)) / 1e3}

    def m_fem():
        try:
            from panto_ros.physics.simulation import simulate_monolithic as run
        except ImportError:
            from panto_ros.physics.catenary.fem import run_coupled as run
        cat = load_catenary('en50318_reference')
        panto = load_pantograph('en50318_reference')
        with threadpool_limits(1):
            c = time.process_time()
            h = run(cat, panto, speed=300 / 3.6, dt=1e-3, x0=0.0, x1=cat.length - 1.0)
            cpu = time.process_time() - c
        return {'fem_us_per_step': cpu / h['time'].size * 1e6}

    def m_window(n=5000):
        try:
            cat = load_catenary('en50318_reference', {'line.repeat': True})
        except Exception as e:
            return {'window': f'n/a ({type(e).__name__})'}
        dt = 1e-3
        panto = load_pantograph('en50318_reference')
        panto.set_speed(300 / 3.6)
        side = PantographSide(panto, PenaltyContact(), dt)
        line = CatenarySide(cat, 300 / 3.6, dt, 1200.0)
        with threadpool_limits(1):
            z, v = line.start(side.initial_force(0.0))
            side.start(z, v)
            wall = np.empty(n)
            cpu = np.empty(n)
            clock, tclock = time.perf_counter_ns, time.thread_time_ns
            for i in range(n):
                f = side.advance(z, v)
                c = tclock()
                t = clock()
                z, v = line.advance(f)
                wall[i] = clock() - t
                cpu[i] = tclock() - c
        wall /= 1e3
        cpu /= 1e3
        return {'window_p50': float(np.percentile(wall, 50)),
                'window_p99': float(np.percentile(wall, 99)),
                'window_cpu_p50': float(np.percentile(cpu, 50)),
                'window_cpu_p99': float(np.percentile(cpu, 99))}

    print(json.dumps(globals()['m_' + sys.argv[1]]()))
""")

MEASUREMENTS = ('simulate', 'tick', 'fem', 'window')
#: Figure, unit, whether larger is better.
FIGURES = (('x_real_time', 'x', True), ('tick_us', 'us', False),
           ('fem_us_per_step', 'us', False), ('window_p50', 'us', False),
           ('window_p99', 'us', False), ('window_cpu_p50', 'us', False),
           ('window_cpu_p99', 'us', False))


def build(rev: str, where: Path) -> Path:
    """Install ``rev`` into a venv under ``where``; return its python."""
    src = where / 'src'
    src.mkdir(parents=True)
    archive = subprocess.run(['git', '-C', str(ROOT), 'archive', rev], check=True,
                             capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(src)], input=archive, check=True)
    venv = where / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    py = venv / 'bin' / 'python'
    ask = 'import sysconfig; print(sysconfig.get_path("purelib"))'
    site = subprocess.run([str(py), '-c', ask], check=True, capture_output=True,
                          text=True).stdout.strip()
    here = [p for p in sys.path if p.endswith('site-packages') and Path(p).is_dir()]
    # This venv's packages (numpy, scipy, pip, setuptools...) after the new venv's own.
    Path(site, 'zz_parent.pth').write_text('\n'.join(here) + '\n')
    # Build isolation takes setuptools and wheel from the package index (or pip's cache).
    subprocess.run([str(py), '-m', 'pip', 'install', '-q', '--no-deps', str(src)], check=True,
                   cwd=str(where))
    return py


def run(py: Path, which: str, env: dict, cwd: Path) -> dict:
    out = subprocess.run([str(py), '-c', WORKER, which], check=True, capture_output=True,
                         text=True, env=env, cwd=str(cwd), timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('rev', help='the git revision to compare with (e.g. c6cac5e)')
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--only', choices=MEASUREMENTS, action='append',
                    help='run only these measurements (repeatable)')
    ap.add_argument('--keep', type=Path, help='build REV here and keep it (reused if there)')
    args = ap.parse_args()
    tmp = None
    if args.keep and (args.keep / 'venv' / 'bin' / 'python').exists():
        py_rev = args.keep / 'venv' / 'bin' / 'python'
    else:
        where = args.keep or Path(tempfile.mkdtemp(prefix='bench_compare_'))
        tmp = None if args.keep else where
        py_rev = build(args.rev, where)
    rev_id = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--short', args.rev],
                            check=True, capture_output=True, text=True).stdout.strip()
    base = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    base['OPENBLAS_NUM_THREADS'] = '1'
    envs = {rev_id: (py_rev, base, py_rev.parent.parent.parent),
            'work': (Path(sys.executable), dict(base, PYTHONPATH=str(ROOT)), ROOT)}
    order = [rev_id, 'work']
    results = {k: [] for k in order}
    try:
        print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; '
              f'{rev_id} against the working tree {ROOT}', flush=True)
        for r in range(args.rounds):
            pair = order if r % 2 == 0 else order[::-1]
            for name in pair:
                py, env, cwd = envs[name]
                got = {}
                for which in args.only or MEASUREMENTS:
                    got.update(run(py, which, env, cwd))
                results[name].append(got)
                shown = ', '.join(f'{k} {v:.1f}' if isinstance(v, float) else f'{k} {v}'
                                  for k, v in got.items())
                print(f'round {r + 1} {name:8s} {shown}', flush=True)
        print(f'{"figure":18s} {rev_id:>10s} {"work":>10s}  ratio (> 1: working tree faster)')
        for key, unit, larger in FIGURES:
            a = [g[key] for g in results[rev_id] if isinstance(g.get(key), float)]
            b = [g[key] for g in results['work'] if isinstance(g.get(key), float)]
            if not b:
                continue
            mb = statistics.median(b)
            if not a:
                print(f'{key:18s} {"n/a":>10s} {mb:10.1f} {unit}')
                continue
            ma = statistics.median(a)
            ratio = mb / ma if larger else ma / mb
            print(f'{key:18s} {ma:10.1f} {mb:10.1f} {unit}  {ratio:.2f}x')
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
