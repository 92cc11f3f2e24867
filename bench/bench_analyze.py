"""Benchmark ``panto analyze`` on one hour at 1 kHz (3.6 million contact-force messages).

The bag is a batch simulation of the monorail pantograph on the rigid conductor rail
(config/catenaries/monorail_rail.yaml, lengthened to 16 000 spans = 80 km with an
override) at 80 km/h for one hour, ticks of 1 ms, written with the project's BagWriter
in the panto_ros layout: ``contact_force`` (WrenchStamped) and ``train/odometry``
(Odometry), one message each per tick, plus the latched ``line/geometry``. The bag is
kept between runs (``--bag``; ``--regenerate`` writes it again), with the batch report
of the simulated arrays beside it (``BAG.batch.json``) to compare the streaming result
with.

Then ``panto analyze BAG --json`` runs in a child process, timed by wall clock, its peak
resident memory read from the kernel (``wait4`` rusage, max RSS); and once more with
``--plot``. Targets (issue 4): wall time < 20 s, peak memory < 1 GB.

    PYTHONPATH=. python bench/bench_analyze.py [--bag DIR] [--regenerate] [--hours 1]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def generate(folder: Path, hours: float, speed_kmh: float) -> dict:
    """Simulate and write the bag; return figures about it."""
    import numpy as np

    from panto_ros.analysis.analyze import geometry_from_catenary
    from panto_ros.bag import BagWriter, cdr
    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics.simulation import simulate

    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    v = speed_kmh / 3.6
    distance = v * 3600.0 * hours
    spans = int(np.ceil(distance / 5.0)) + 2
    line = load_catenary('monorail_rail', {'n_spans': spans, 'evaluation_spans': [6, spans]})
    t0 = time.perf_counter()
    res = simulate(load_pantograph('monorail'), line, speed=v, distance=distance)
    t_sim = time.perf_counter() - t0
    geo = geometry_from_catenary(line)
    geo['supports'] = geo['supports'][:2000]  # keep the latched message small
    geo['note'] = 'supports every 5 m; list cut to the first 2000 for the benchmark'
    t0 = time.perf_counter()
    n = res.time.size
    stamp = np.round(res.time * 1e9).astype(np.int64)
    with BagWriter(folder, overwrite=True) as w:
        w.add_topic('line/geometry', 'std_msgs/msg/String')
        w.write('line/geometry', cdr.string(json.dumps(geo)), 0)
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('train/odometry', 'nav_msgs/msg/Odometry')
        block = 100_000
        speed = np.full(block, v)
        for a in range(0, n, block):
            b = min(n, a + block)
            fw = cdr.wrench_stamped(stamp[a:b], res.force[a:b])
            od = cdr.odometry(stamp[a:b], res.position[a:b], speed[:b - a])
            for i in range(b - a):
                t = int(stamp[a + i])
                w.write('contact_force', fw[i].tobytes(), t)
                w.write('train/odometry', od[i].tobytes(), t)
    t_write = time.perf_counter() - t0
    # The batch report on the in-memory arrays, for comparison with the streaming one.
    batch = res.quality(20.0).as_dict()
    Path(str(folder) + '.batch.json').write_text(json.dumps(batch))
    size = sum(p.stat().st_size for p in folder.iterdir())
    return {'messages_force': int(n), 'simulate_s': t_sim, 'write_s': t_write,
            'bag_bytes': size}


def run_analyze(bag: Path, extra: list[str]) -> tuple[float, float, dict, float]:
    """Run panto analyze in a child; return wall s, peak RSS MB, JSON output, CPU s."""
    cmd = [sys.executable, '-m', 'panto_ros.cli', 'analyze', str(bag), '--json',
           '--no-progress', *extra]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.PIPE, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        err = proc.stderr.read().decode()
        if proc.returncode != 0:
            raise SystemExit(f'panto analyze failed ({proc.returncode}): {err}')
        out.seek(0)
        doc = json.loads(out.read())
    cpu = usage.ru_utime + usage.ru_stime
    return wall, usage.ru_maxrss / 1024.0, doc, cpu  # ru_maxrss is in KiB on Linux


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', default=os.path.join(tempfile.gettempdir(), 'panto_bench_1h'))
    ap.add_argument('--regenerate', action='store_true')
    ap.add_argument('--hours', type=float, default=1.0)
    ap.add_argument('--speed', type=float, default=80.0, help='km/h')
    ap.add_argument('--repeat', type=int, default=2, help='runs per case (best is shown)')
    ap.add_argument('--generate-only', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    bag = Path(args.bag)
    if args.generate_only:
        info = generate(bag, args.hours, args.speed)
        print(f'  simulated {info["messages_force"]:,} ticks in {info["simulate_s"]:.1f} s; '
              f'wrote {2 * info["messages_force"] + 1:,} messages in {info["write_s"]:.1f} s; '
              f'bag {info["bag_bytes"] / 1e6:.0f} MB', flush=True)
        return 0
    if args.regenerate or not (bag / 'metadata.yaml').is_file():
        print(f'generating {args.hours:g} h at 1 kHz into {bag} ...', flush=True)
        # In a child, so this process stays small: a child forked from a big parent
        # would report the parent's pages in its peak RSS.
        subprocess.run([sys.executable, __file__, '--generate-only', '--bag', str(bag),
                        '--hours', str(args.hours), '--speed', str(args.speed)],
                       check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    else:
        print(f'using the existing bag {bag} (--regenerate to write it again)')
    print(f'machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} '
          f'(other work on the machine slows the wall times)')
    for label, plot in (('analyze --json', False), ('analyze --json --plot', True)):
        runs = []
        for _ in range(max(1, args.repeat)):
            extra = ['--plot', tempfile.mkdtemp(prefix='panto_bench_plots_')] if plot else []
            runs.append(run_analyze(bag, extra))
        wall, rss, doc, cpu = min(runs, key=lambda r: r[0])
        q = doc['quality']
        print(f'{label}: wall {wall:.1f} s (best of {len(runs)}: '
              f'{", ".join(f"{r[0]:.1f}" for r in runs)}; target < 20 s; CPU '
              f'{min(r[3] for r in runs):.1f} s), peak RSS '
              f'{max(r[1] for r in runs):.0f} MB (target < 1024 MB); '
              f'{doc["samples_total"]:,} force messages, '
              f'{doc["samples_total"] / wall / 1e6:.2f} M msg/s')
        print(f'  Fm {q["fm"]:.3f} N, s {q["s"]:.3f} N, min {q["min"]:.2f}, max {q["max"]:.2f}, '
              f'over {q["distance"] / 1000:.1f} km; dominant '
              f'{doc["dominant_frequency_hz"]:.2f} Hz')
        batch_path = Path(str(bag) + '.batch.json')
        if batch_path.is_file():
            batch = json.loads(batch_path.read_text())
            keys = ('fm', 's', 'min', 'max', 'offline_rate', 'distance', 'duration')
            rel = max(abs(q[k] - batch[k]) / max(abs(batch[k]), 1e-12) for k in keys)
            print(f'  vs the batch quality.compute on the simulated arrays: largest relative '
                  f'difference {rel:.1e} over {", ".join(keys)}; samples '
                  f'{q["samples"]} vs {batch["samples"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
