"""Robustness of the rig loop to a rig and a pantograph that are not what the bridge is told.

The acceptance grid of issue 22, one factor at a time around the fidelity case (bridge
told 5 ms / 40 Hz / damping 0.7, 2 kg segment, 0.5 N rms noise; en50318_reference;
250 km/h; the 'model' predictor with the shipped rig's head_from_force): the true
actuator delay off by -1 / +1 ms, its natural frequency off by -20 / +20 %, the
pantograph on the rig off by -30 / -15 / +15 / +30 % (the panhead mass alone, the one
parameter the loop is sensitive to, and every mass, stiffness and damping together,
masses one way and springs and dampers the other), the issue's combined case, and
segments of 0.5 and 3 kg (known to the bridge). For each cell: truth (the panhead-
segment force) against the pure simulation of the true pantograph (Fm, s, max, min %),
the reported force against the truth (s %), the envelope, the product's verdict
(tripped by the envelope, degraded by the model watch with its reasons, or passed) and
the issue's target judged on both: exact knowledge s within 2 %, max within 5 %,
reported s within 2 % of the truth, and not degraded (a false alarm fails); pantograph
+/-15 % stable and s within 5 %; +/-30 % stable; an actuator off s within 5 % or the
run degraded; and no cell passed while the truth's Fm or s is off by more than 5 %.

    python bench/bench_rig_robust.py [--quick] [--lines simple,en50318_modal_window] [--open-loop]

--quick: the simple line only. The full grid (both lines) takes about 16 x 3 s on
simple and 16 x 40 s on the modal window here (shared machine, 2 workers).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import time

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics.rig import loop
from panto_ros.physics.rig.plant import perturbed_pantograph, wrong_rig

PANTOGRAPH = 'en50318_reference'
SPEED = 250.0 / 3.6
LINES = ('simple', 'en50318_modal_window')


def _both(f: float) -> dict:
    return {'masses.*': f, 'stiffness.*': 2.0 - f, 'damping.*': 2.0 - f}


#: (name, kind, pantograph factors, true-rig changes, told-rig changes)
CELLS = [('exact', 'exact', {}, {}, {})]
CELLS += [(f'delay {d:+g} ms', 'actuator', {}, {'delay': 0.005 + d / 1e3}, {})
          for d in (-1.0, 1.0)]
CELLS += [(f'f_n {p:+g} %', 'actuator', {}, {'natural_hz': 40.0 * (1 + p / 100)}, {})
          for p in (-20.0, 20.0)]
CELLS += [(f'head mass {p:+g} %', f'pantograph {abs(p):g} %',
           {'masses.head': 1 + p / 100}, {}, {}) for p in (-30.0, -15.0, 15.0, 30.0)]
CELLS += [(f'all params {p:+g} %', f'pantograph {abs(p):g} %', _both(1 + p / 100), {}, {})
          for p in (-30.0, -15.0, 15.0, 30.0)]
CELLS += [('issue case', 'pantograph 15 %',
           {'masses.head': 1.15, 'stiffness.head': 0.8, 'damping.frame': 2.0}, {}, {})]
CELLS += [(f'segment {m:g} kg', 'exact', {}, {}, {'segment_mass': m}) for m in (0.5, 3.0)]


def product_verdict(out: dict) -> str:
    """Return what the product says of the run: tripped, degraded (the watch) or passed."""
    if out['would_trip'] is not None:
        return 'tripped'
    return 'degraded' if out['watch']['degraded_reasons'] else 'passed'


def verdict(kind: str, out: dict) -> str:
    """Return the issue's target for the cell's kind, judged on its measured figures.

    The product's own verdict (``product_verdict``) counts where the issue lets it: an
    actuator identified with an error meets its row within 5 % OR degraded with the
    reason, and no cell may pass while the truth's Fm or s is off by more than 5 %.
    """
    tr, rep, trip = out['truth'], out['reported'], out['would_trip']
    stable = trip is None
    said = product_verdict(out)
    off = max(abs(tr['fm']), abs(tr['s'])) > 5
    if said == 'passed' and off:
        return 'FAIL (passed, truth off)'
    if kind == 'exact':
        ok = stable and abs(tr['s']) < 2 and abs(tr['max']) < 5 and abs(rep['s']) < 2
        if ok and said != 'passed':
            return 'FAIL (false alarm)'
    elif kind == 'pantograph 15 %':
        ok = stable and abs(tr['s']) < 5
    elif kind == 'pantograph 30 %':
        ok = stable
    else:  # an actuator identified with an error: within 5 %, or degraded with the reason
        ok = stable and (abs(tr['s']) < 5 or said == 'degraded')
    return 'pass' if ok else 'FAIL'


def one(job):
    line, open_loop, (name, kind, factors, true_changes, told_changes) = job
    base = loop.fidelity_case_rig(load_rig('virtual'), 0.005, 40.0)
    if open_loop:
        base = base.with_values(head_from_force=False)
    told = wrong_rig(base, **told_changes)
    true = wrong_rig(told, **true_changes)
    t = time.perf_counter()
    out = loop.wrong_rig_run(load_pantograph(PANTOGRAPH),
                             perturbed_pantograph(load_pantograph(PANTOGRAPH), factors),
                             load_catenary(line), told, speed=SPEED, true_rig=true)
    out['wall_s'] = time.perf_counter() - t
    return line, name, kind, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='the simple line only')
    ap.add_argument('--lines', default=','.join(LINES))
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--cells', default='',
                    help='only the cells whose name contains one of these (comma-separated)')
    ap.add_argument('--open-loop', action='store_true',
                    help="the model's panhead not pinned to the measured force "
                    '(head_from_force false: the scheme before issue 22)')
    args = ap.parse_args()
    lines = ['simple'] if args.quick else args.lines.split(',')
    rig = load_rig('virtual')
    pinned = rig.head_from_force and not args.open_loop
    print(f'rig {rig.name!r}, head_from_force {str(pinned).lower()}; pantograph '
          f'{PANTOGRAPH}; 250 km/h; told 5 ms / 40 Hz / 0.7, 2 kg')
    t0 = time.perf_counter()
    keep = [c for c in args.cells.split(',') if c]
    cells = [c for c in CELLS if not keep or any(k in c[0] for k in keep)]
    jobs = [(line, args.open_loop, cell) for line in lines for cell in cells]
    with cf.ProcessPoolExecutor(max_workers=args.workers) as ex:
        results = list(ex.map(one, jobs))
    print(f'| line | cell | truth Fm % | s % | max % | min % | reported s % | envelope | '
          f'product | target | wall s |\n|{" --- |" * 11}')
    failed = 0
    for line, name, kind, out in results:
        tr, rep, trip = out['truth'], out['reported'], out['would_trip']
        v = verdict(kind, out)
        failed += not v.startswith('pass')
        env = f'{trip["code"]} at {trip["t"]:.2f} s' if trip else 'ok'
        print(f'| {line} | {name} | {tr["fm"]:+.2f} | {tr["s"]:+.2f} | {tr["max"]:+.2f} | '
              f'{tr["min"]:+.2f} | {rep["s"]:+.2f} | {env} | {product_verdict(out)} | {v} | '
              f'{out["wall_s"]:.0f} |')
    print(f'{len(results)} cells, {failed} failed, {time.perf_counter() - t0:.0f} s')
    for line, name, _kind, out in results:
        for reason in out['watch']['degraded_reasons']:
            print(f'  {line} / {name}: {reason[:150]}')


if __name__ == '__main__':
    main()
