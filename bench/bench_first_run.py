"""The README's first command, again and again: how many default ``panto run``s pass.

Runs ``panto run`` with no arguments (config/hil.yaml: 8.64 s at 1 kHz, realtime, all
nodes) ``--runs`` times (default 20), one after the other, each in a fresh working
directory, and for each prints the exit code, the verdict and its reasons, the
catenary's bridged steps, and every stream's samples per node: taken, missed and where
(the quality report's ``losses``: lost in transport, overwritten in a reader's history,
sent before the reader listened) and whether the bag is complete. A cyclictest
(bench_latency.py, ``--latency-s`` at SCHED_FIFO 20) runs right before and right after
each run, in the same minute: a run is on a quiet machine when both maxima are below
``--quiet-ms`` (5 ms); the loop's own largest wake-up lateness is printed beside them
(a stall during the run that neither cyclictest saw shows there), and the load average
at its end. The totals: passed and degraded runs (of all, and of the quiet ones), the
range of the cyclictest maxima and of the load, and the lost samples per node and
stream.

Each run holds /tmp/panto_realtime.lock with its cyclictest (released between runs,
so other realtime work on the machine interleaves but never overlaps); ``--no-lock``
when the caller holds it. ``--fresh`` first clones this work tree's HEAD into a
temporary folder, installs it into a new venv (``pip install .``, as the README says)
and runs that venv's ``panto``: a fresh install. Honours ROS_DOMAIN_ID.

    python bench/bench_first_run.py [--runs 20] [--fresh] [--keep] [--no-lock]

Not a test.
"""

import argparse
import collections
import contextlib
import fcntl
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
LOCK = '/tmp/panto_realtime.lock'


@contextlib.contextmanager
def realtime_lock(enabled: bool):
    """Hold the machine's realtime lock (flock) for the block."""
    if not enabled:
        yield
        return
    fd = os.open(LOCK, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def fresh_install(work: Path) -> Path:
    """Clone HEAD into ``work``, pip install it into a new venv there; return its panto."""
    src, venv = work / 'panto_ros', work / 'venv'
    subprocess.run(['git', 'clone', '-q', str(ROOT), str(src)], check=True)
    subprocess.run([sys.executable, '-m', 'venv', str(venv)], check=True)
    subprocess.run([str(venv / 'bin' / 'pip'), 'install', '-q', '.'], cwd=src, check=True)
    return venv / 'bin' / 'panto'


def cyclictest(seconds: float) -> tuple[float, str]:
    """Run bench_latency.py; return its max lateness (ms) and its summary line."""
    out = subprocess.run([sys.executable, str(ROOT / 'bench' / 'bench_latency.py'),
                          '--seconds', str(seconds)], capture_output=True, text=True,
                         check=True).stdout
    line = out.splitlines()[0]
    m = re.search(r'max ([0-9.]+) ms', line)
    return (float(m.group(1)) if m else float('nan')), line


def one_run(panto: Path, cwd: Path, timeout: float) -> dict:
    """Run ``panto run`` in ``cwd``; return its exit code, reports and timings."""
    t0 = time.monotonic()
    proc = subprocess.run([str(panto), 'run'], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)
    wall = time.monotonic() - t0
    bags = sorted(cwd.glob('panto_run_*'))
    # The 1-minute load average at the run's end: the machine is often shared.
    out = {'exit': proc.returncode, 'wall_s': wall, 'load': os.getloadavg()[0],
           'tail': proc.stdout[-2000:] + proc.stderr[-2000:]}
    if not bags:
        return out
    bag = bags[-1]
    for key, name in (('quality', 'quality_report.json'), ('loop', 'loop_report.json'),
                      ('line', 'line_report.json')):
        path = bag / name
        out[key] = json.loads(path.read_text()) if path.is_file() else None
    out['bag'] = bag
    return out


def show(k: int, res: dict, latency: str) -> None:
    """Print one run."""
    q, loop, line = res.get('quality') or {}, res.get('loop') or {}, res.get('line') or {}
    j = loop.get('jitter_us') or {}
    print(f'run {k}: exit {res["exit"]}, verdict {q.get("verdict")}, {res["wall_s"]:.1f} s, '
          f'load average {res["load"]:.2f}; '
          f'bridged {line.get("gaps")}, catenary lag max {line.get("max_lag_steps")} steps; '
          f'overruns {loop.get("overruns")} of {loop.get("ticks")}, jitter max '
          f'{(j.get("max") or 0) / 1e3:.1f} ms')
    print(f'  cyclictest {latency}')
    for r in q.get('reasons') or []:
        print(f'  degraded: {r}')
    for node, streams in sorted((q.get('losses') or {}).items()):
        for topic, e in sorted(streams.items()):
            missed = int(e.get('missed') or 0) + int(e.get('before_start') or 0)
            print(f'  {node:<16} {topic.lstrip("/"):<16} taken {e.get("taken"):>6}, missed '
                  f'{missed:>4} (lost {e.get("lost")}, overwritten {e.get("overwritten")}, '
                  f'before start {e.get("before_start")}), depth {e.get("depth")}'
                  + (f', backlog max {e["max_backlog"]}' if e.get('max_backlog') is not None
                     else ''))
    bag = q.get('bag')
    if bag is not None:
        print('  bag complete' if bag.get('complete') else
              f'  bag NOT complete: {bag.get("missing")}')
    if res['exit'] not in (0, 4) or not q:
        print('  output tail:\n    ' + res['tail'].replace('\n', '\n    '))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument('--latency-s', type=float, default=5.0)
    ap.add_argument('--quiet-ms', type=float, default=5.0)
    ap.add_argument('--fresh', action='store_true', help='clone HEAD and pip install it')
    ap.add_argument('--keep', action='store_true', help='keep the bags')
    ap.add_argument('--no-lock', action='store_true', help='the caller holds the lock')
    ap.add_argument('--timeout', type=float, default=180.0)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix='bench_first_run_'))
    panto = fresh_install(work) if args.fresh else Path(sys.executable).parent / 'panto'
    print(f'panto: {panto}; ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}; '
          f'{args.runs} runs; work in {work}')
    totals = collections.Counter()
    lost = collections.Counter()
    verdicts = collections.Counter()
    quiet = collections.Counter()
    maxima, loads = [], []
    for k in range(1, args.runs + 1):
        cwd = work / f'run_{k}'
        cwd.mkdir()
        with realtime_lock(not args.no_lock):
            started = time.strftime('%H:%M:%S')
            before_ms, before = cyclictest(args.latency_s)
            res = one_run(panto, cwd, args.timeout)
            after_ms, after = cyclictest(args.latency_s)
        max_ms, latency = max(before_ms, after_ms), f'before {before}\n  after  {after}'
        maxima.append(max_ms)
        loads.append(res['load'])
        q, line = res.get('quality') or {}, res.get('line') or {}
        verdict = q.get('verdict') or f'exit {res["exit"]}'
        verdicts[verdict] += 1
        is_quiet = max_ms < args.quiet_ms
        quiet[('quiet' if is_quiet else 'loaded', verdict)] += 1
        totals['bridged'] += int(line.get('gaps') or 0)
        totals['exit 0'] += res['exit'] == 0
        for node, streams in (q.get('losses') or {}).items():
            for topic, e in streams.items():
                lost[(node, topic.lstrip('/'))] += (int(e.get('missed') or 0)
                                                    + int(e.get('before_start') or 0))
        print(f'[{started}]', end=' ')
        show(k, res, latency)
        sys.stdout.flush()
        if not args.keep and res.get('bag'):
            shutil.rmtree(res['bag'], ignore_errors=True)
    print(f'\n{args.runs} runs: ' + ', '.join(f'{v} {n}' for v, n in verdicts.most_common())
          + f'; exit 0 in {totals["exit 0"]}; {totals["bridged"]} steps bridged in all')
    print(f'cyclictest max (the larger of before and after) {min(maxima):.1f}-'
          f'{max(maxima):.1f} ms; load average {min(loads):.2f}-{max(loads):.2f}')
    for (where, verdict), n in sorted(quiet.items()):
        print(f'  {where} machine (cyclictest max {"<" if where == "quiet" else ">="} '
              f'{args.quiet_ms:g} ms): {n} {verdict}')
    print('samples missed in all runs, per node and stream:')
    for (node, topic), n in sorted(lost.items()):
        print(f'  {node:<16} {topic:<16} {n}')
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
