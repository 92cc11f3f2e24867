"""How faithful was a realtime rig run? Truth against the pure simulation, from its bag.

Reads ``rig/truth`` (virtual_rig's true panhead-segment force, rig-stamped) and
``contact_force`` (the bridge's reported force, line-stamped) and lines them up: the
loop's line step n was measured at the rig's sample ``close + n``, found as the shift
that best matches the two. The pure simulation is the same case run without the rig
(``panto simulate``'s coupled step, the train ramping in over the rig config's
``speed_ramp`` as the catenary node does beside a rig; a run past the line's end on
its spans repeated, as panto run runs it), so its positions are the run's.
Prints Fm / s / max / min of the truth against the pure simulation and s of the
reported force against the truth (20 Hz, the line's evaluation window), as
bench_rig_robust and the rig report state them. No DDS; not timed.

    python bench/bench_rig_truth.py BAG [--truth-record NPY] [--rig virtual]
        [--pantograph NAME] [--catenary simple] [--speed 250]

A loaded recorder may lose samples: then ``--truth-record`` (virtual_rig's
``truth_record_path``) gives the whole truth, and the reported force is the
quality_monitor's figures (it takes every sample; unfiltered, against the truth
unfiltered over its window).
"""

import argparse
import json

import numpy as np

from panto_ros.bag import BagReader
from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics import quality
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.loop import FILTER_HZ, errors_pct
from panto_ros.physics.simulation import CatenarySide, PantographSide


def read(bag: str):
    """Return (truth steps, truth force), (line steps, reported force) of ``bag``."""
    rows = {'/rig/truth': [], '/contact_force': []}
    with BagReader(bag) as r:
        decs = {t: r.decoder(t) for t in rows}
        for topic, _, _, data in r.messages(list(rows)):
            m = decs[topic](data)
            st = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            f = m.effort[0] if topic == '/rig/truth' else m.wrench.force.z
            rows[topic].append((st, f))
    return [np.array(rows[t]) for t in ('/rig/truth', '/contact_force')]


def align(truth: np.ndarray, rep: np.ndarray, dt: float):
    """Return the rig sample the loop closed at and the truth on the line's steps.

    ``truth``: (sample index, force) rows; ``rep``: (stamp s, force) rows.
    """
    tn = truth[:, 0].astype(int)
    rn = np.round(rep[:, 0] / dt).astype(int)
    full = np.full(tn.max() + 1, np.nan)
    full[tn] = truth[:, 1]
    sel = rn > 0
    rn, rf = rn[sel], rep[sel, 1]
    best = None
    for close in range(0, len(full) - rn.max()):
        d = full[close + rn[::10]] - rf[::10]
        if np.isnan(d).mean() > 0.6:  # a lossy bag still lines up
            continue
        e = np.nanmean(d * d)
        if best is None or e < best[0]:
            best = (e, close)
    return best[1], full


def pure(pantograph, catenary, speed: float, dt: float, steps: int, ramp: float):
    """Return (time, position, force) of the pure coupled run with the rig's speed ramp."""
    contact = PenaltyContact()
    pantograph.set_speed(speed)
    side = PantographSide(pantograph, contact, dt)
    line = CatenarySide(catenary, speed, dt, 0.0, ramp=ramp)
    zw, vw = line.start(side.initial_force(0.0))
    side.start(zw, vw)
    out = np.empty((steps, 3))
    for n in range(steps):  # simulate()'s tick: the pantograph, then the line
        f = side.advance(zw, vw)
        zw, vw = line.advance(f)
        out[n] = (line.time, line.position, f)
    return out


def stats(force, pos, t, window) -> dict:
    r = quality.compute(force, pos, time=t, filter_hz=FILTER_HZ, fs=1.0 / (t[1] - t[0]),
                        window=window)
    return {'fm': float(r.fm), 's': float(r.s), 'max': float(r.max), 'min': float(r.min)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('--rig', default='virtual')
    ap.add_argument('--pantograph', default='en50318_reference')
    ap.add_argument('--catenary', default='simple')
    ap.add_argument('--speed', type=float, default=250.0, help='km/h')
    ap.add_argument('--dt', type=float, default=1e-3)
    ap.add_argument('--truth-record', metavar='NPY', help="virtual_rig's truth_record_path "
                    '(the whole truth; default: rig/truth in the bag)')
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args()
    truth, rep = read(args.bag)
    truth[:, 0] = np.round(truth[:, 0] / args.dt)
    if args.truth_record:
        truth = np.load(args.truth_record)[:, :2]
    close, full = align(truth, rep, args.dt)
    monitor = json.load(open(f'{args.bag}/quality_report.json'))
    # The loop's steps: the monitor paired every one (the bag may lack some).
    n_steps = max(int(monitor['counts'].get('paired') or 0),
                  int(np.round(rep[:, 0].max() / args.dt)))
    steps = np.arange(1, n_steps + 1)
    tf = full[np.minimum(close + steps, len(full) - 1)]
    rn = np.round(rep[:, 0] / args.dt).astype(int)
    complete = np.array_equal(np.unique(rn[rn > 0]), steps)
    cat = load_catenary(args.catenary)
    if steps.max() * args.dt * args.speed / 3.6 > cat.length:
        # As panto run runs a longer run (plan.line_overrides): the spans repeated.
        cat = load_catenary(args.catenary, {'line.repeat': True})
    ref = pure(load_pantograph(args.pantograph), cat, args.speed / 3.6, args.dt,
               int(steps.max()), load_rig(args.rig).speed_ramp)
    t, pos = ref[steps - 1, 0], ref[steps - 1, 1]
    window = cat.evaluation_window()
    if window is not None and not np.isfinite(window[1]):
        window = (window[0], float(pos[-1]))
    missing = int(np.isnan(tf).sum())
    if missing:
        raise SystemExit(f"{args.bag}: the truth lacks {missing} of the loop's {n_steps} "
                         'samples (the recorder lost them): give --truth-record')
    p = stats(ref[:, 2], ref[:, 1], ref[:, 0], window)
    tr = stats(tf, pos, t, window)
    if complete:
        rf = np.empty(n_steps)
        rf[rn[rn > 0] - 1] = rep[rn > 0, 1]
        re, how = stats(rf, pos, t, window), '20 Hz, the bag'
        vs = errors_pct(re, tr)
    else:
        # The bag lost some: the monitor's figures (it took every sample), unfiltered,
        # against the truth unfiltered over the monitor's window.
        ev = monitor['evaluation']
        w = ev['window']
        w = (w[0], float(pos[-1]) if w[1] is None else w[1])
        r = quality.compute(tf, pos, time=t, filter_hz=None, fs=1.0 / args.dt, window=w)
        tr_raw = {'fm': float(r.fm), 's': float(r.s), 'max': float(r.max), 'min': float(r.min)}
        re = {k: float(ev[k]) for k in ('fm', 's', 'max', 'min')}
        how = "unfiltered, quality_monitor's (the bag lost samples)"
        # (the truth's unfiltered min is 0 at a contact loss: no relative error there)
        vs = {k: 100.0 * (re[k] - v) / v if v else float('nan') for k, v in tr_raw.items()}
    out = {'close_sample': close, 'steps': n_steps, 'pure': p, 'truth': tr, 'reported': re,
           'reported_from': how, 'truth_vs_pure': errors_pct(tr, p), 'reported_vs_truth': vs}
    if args.json:
        print(json.dumps(out))
        return
    e, r = out['truth_vs_pure'], out['reported_vs_truth']
    print(f"{args.bag}: {out['steps']} line steps, loop closed at rig sample {close}; "
          f"truth vs pure Fm {e['fm']:+.2f} / s {e['s']:+.2f} / max {e['max']:+.2f} / min "
          f"{e['min']:+.2f} %; reported vs truth s {r['s']:+.2f} % ({out['reported_from']})")


if __name__ == '__main__':
    main()
