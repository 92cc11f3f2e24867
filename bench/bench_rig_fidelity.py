"""Fidelity of the virtual-rig loop: compensated and uncompensated against the reference.

The issue-9 case (en50318_reference on en50318_modal_window at 250 km/h, actuator
damping 0.7, 2 kg segment, 0.5 N rms load-cell noise; force filtered at 20 Hz over the
evaluation window, as EN 50318) for each (delay, natural frequency) of the issue's
table, with no compensation, the simple Taylor scheme and the line-model prediction.
Prints Fm, s, max, min errors (%) against the pure simulation and the targets:
at 2 ms / 40 Hz Fm within 0.5 %, s within 2 %, max within 5 %; at 5 ms s within 5 %.
Runs on two processes; each run takes 10-20 s here (shared machine).

    python bench/bench_rig_fidelity.py [--cases 2:40,5:40] [--predictors none,taylor,line]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import time

from panto_ros.commands.rig import fidelity_reference, fidelity_run
from panto_ros.config import load_rig
from panto_ros.physics.rig import loop

CASES = [(1.0, 60.0), (2.0, 40.0), (5.0, 40.0), (5.0, 100.0)]


def one(job):
    rig, delay_ms, fn, pred = job
    t = time.perf_counter()
    out = fidelity_run(rig, delay_ms / 1e3, fn, pred)
    out['wall_s'] = time.perf_counter() - t
    return job[1:], out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--cases', default=','.join(f'{d:g}:{f:g}' for d, f in CASES),
                    help='delay_ms:natural_hz,...')
    ap.add_argument('--predictors', default='none,taylor,line')
    ap.add_argument('--workers', type=int, default=2)
    args = ap.parse_args()
    cases = [tuple(float(x) for x in c.split(':')) for c in args.cases.split(',')]
    preds = args.predictors.split(',')
    rig = load_rig('virtual')
    t0 = time.perf_counter()
    ref = fidelity_reference()
    print(f'reference: Fm {ref["fm"]:.2f} N, s {ref["s"]:.2f} N, max {ref["max"]:.2f} N, '
          f'min {ref["min"]:.2f} N ({time.perf_counter() - t0:.1f} s)')
    jobs = [(rig, d, f, p) for d, f in cases for p in preds]
    with cf.ProcessPoolExecutor(max_workers=args.workers) as ex:
        results = list(ex.map(one, jobs))
    print(f'{"delay":>6} {"f_n":>6} {"predictor":>9} {"Fm %":>7} {"s %":>8} {"max %":>8} '
          f'{"min %":>8}  envelope')
    for (d, f, p), out in results:
        e = loop.errors_pct(out, ref)
        trip = out['would_trip']
        print(f'{d:4g}ms {f:4g}Hz {p:>9} {e["fm"]:+7.2f} {e["s"]:+8.1f} {e["max"]:+8.1f} '
              f'{e["min"]:+8.1f}  {trip["code"] + " at %.2f s" % trip["t"] if trip else "ok"}'
              f'  ({out["wall_s"]:.0f} s)')
    for (d, f, p), out in results:
        e = loop.errors_pct(out, ref)
        if (d, f) == (2.0, 40.0) and p == 'line':
            ok = abs(e['fm']) <= 0.5 and abs(e['s']) <= 2.0 and abs(e['max']) <= 5.0
            print(f'target 2 ms / 40 Hz (Fm 0.5 %, s 2 %, max 5 %): {"met" if ok else "MISSED"}')
        if (d, f) == (5.0, 40.0) and p == 'line':
            print(f'target 5 ms / 40 Hz (s 5 %): {"met" if abs(e["s"]) <= 5.0 else "MISSED"}')


if __name__ == '__main__':
    main()
