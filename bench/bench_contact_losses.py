"""What the rig's force checks do with a faithful loop: pure runs through the envelope.

The contact_chatter limit (``limits.chatter_count`` losses within ``chatter_window``)
must trip the HIL loop's own limit cycle and never a faithful run. This runs the pure
simulation (no rig, no delay: the contact force a perfect HIL loop reproduces) of each
pantograph on each line and speed, whole line, and feeds every sample to the rig's
:class:`~panto_ros.physics.rig.envelope.Envelope` with the shipped rig's limits and with
``chatter_count`` set to each of ``--counts``. Printed per case: the contact losses
(force below ``contact_min``, ended by a landing above ten times it), the most within
the chatter window, and the first trip of each envelope (none, force, contact_loss,
contact_chatter), with its time and position.

    python bench/bench_contact_losses.py [--lines simple,en50318_modal_window]
        [--pantographs en50318_reference,dsa380_three_mass] [--speeds 250,300,320]
        [--counts 2,3] [--rig virtual]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics.rig.envelope import Envelope
from panto_ros.physics.simulation import simulate


def losses(t: np.ndarray, force: np.ndarray, low: float, window: float) -> tuple[int, int]:
    """Return the contact losses and the most of them that start within ``window`` s."""
    starts, lost = [], False
    high = 10.0 * max(low, 1.0)  # the envelope's landing, so noise about zero counts once
    for ti, fi in zip(t, force):
        if not lost and fi < low:
            lost = True
            starts.append(ti)
        elif lost and fi > high:
            lost = False
    most = 0
    for i, ti in enumerate(starts):
        most = max(most, int(np.searchsorted(starts, ti + window, side='right')) - i)
    return len(starts), most


def first_trip(limits, t: np.ndarray, force: np.ndarray) -> str:
    """Return the envelope's first trip on this force (closed-loop checks), in words."""
    env = Envelope(limits)
    for ti, fi in zip(t, force):
        trip = env.check(float(ti), z=0.0, v=0.0, a=0.0, force=float(fi))
        if trip is not None:
            return f'{trip.code} at {ti:.2f} s'
    return 'none'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--lines', default='simple,en50318_modal_window,en50318_reference')
    ap.add_argument('--pantographs', default='en50318_reference,dsa380_three_mass,hs_modal')
    ap.add_argument('--speeds', default='250,300,320', help='km/h')
    ap.add_argument('--counts', default='2,3', help='chatter_count values to try')
    ap.add_argument('--rig', default='virtual')
    args = ap.parse_args()
    shipped = load_rig(args.rig).limits
    counts = [int(c) for c in args.counts.split(',')]
    print(f'rig {args.rig!r}: contact_min {shipped.contact_min:g} N, chatter window '
          f'{shipped.chatter_window * 1e3:.0f} ms, shipped chatter_count '
          f'{shipped.chatter_count}; force_max {shipped.force_max:g} N for '
          f'{shipped.force_time * 1e3:.0f} ms')
    print(f'{"line":22s} {"pantograph":18s} {"km/h":>5s} {"min N":>7s} {"max N":>7s} '
          f'{"losses":>6s} {"most/win":>8s}  ' + '  '.join(f'{"count " + str(c):22s}'
                                                          for c in counts))
    for line in args.lines.split(','):
        for panto in args.pantographs.split(','):
            for kmh in (float(v) for v in args.speeds.split(',')):
                t0 = time.perf_counter()
                cat = load_catenary(line)
                distance = None if math.isfinite(cat.length) else 1000.0
                r = simulate(load_pantograph(panto), cat, speed=kmh / 3.6, distance=distance)
                t, f = np.asarray(r.time), np.asarray(r.force)
                n, most = losses(t, f, shipped.contact_min, shipped.chatter_window)
                trips = [first_trip(dataclasses.replace(shipped, chatter_count=c), t, f)
                         for c in counts]
                print(f'{line:22s} {panto:18s} {kmh:5.0f} {f.min():7.1f} {f.max():7.1f} '
                      f'{n:6d} {most:8d}  ' + '  '.join(f'{x:22s}' for x in trips)
                      + f'  ({time.perf_counter() - t0:.0f} s)', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
