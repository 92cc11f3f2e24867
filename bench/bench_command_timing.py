"""When did each loop command act at the rig? Read from a realtime rig run's bag (issue 22).

virtual_rig's ``rig/truth`` carries the true segment position, which its actuator
(delay, second-order response, no noise) makes from the commands it applied, held
over each period. Run backwards through the exact sampled model of the rig config
(panto_ros/physics/rig/watch.py ``taps``) it gives the command applied over every
period, to rounding; each is matched to the recorded ``rig/actuator/command`` and to
the sample it answered (the newest actuator state the rig published before the
command, by the DDS source timestamps). The bridge dates a command one period after
that sample (``command_lag``); the counts say how many acted then (lag 1), earlier
(lag 0: before it was sent) or later. Needs saturation-free motion (the loop's).
Not a test; no DDS.

    python bench/bench_command_timing.py BAG [--rig virtual]
"""

import argparse

import numpy as np

from panto_ros.bag import BagReader
from panto_ros.config import load_rig
from panto_ros.physics.rig.watch import taps


def read(bag: str):
    """Return (truth, state, command) rows: (source ns, stamp s, position m)."""
    topics = ['/rig/truth', '/rig/actuator/state', '/rig/actuator/command']
    rows = {t: [] for t in topics}
    with BagReader(bag) as r:
        decs = {t: r.decoder(t) for t in topics}
        for topic, _, _, pub, data in r.messages_with_publish_time(topics):
            m = decs[topic](data)
            if topic == '/rig/actuator/command':
                rows[topic].append((pub, np.nan, m.data[0]))
            else:
                st = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                rows[topic].append((pub, st, m.position[0]))
    return [np.array(rows[t], dtype=float) for t in topics]


def lags(bag: str, rig_name: str = 'virtual') -> dict:
    """Return {lag in periods: commands} and the unmatched periods of ``bag``."""
    act = load_rig(rig_name).actuator
    truth, state, cmd = read(bag)
    dt = float(np.median(np.diff(state[:, 1])))
    if np.any(np.abs(np.diff(truth[:, 1]) - dt) > 1e-6):
        raise SystemExit(f'{bag}: rig/truth has gaps; the inversion needs every period')
    d, b1, b2, b3, tr, det = taps(dt, act.delay, act.natural_hz, act.damping)
    y = truth[:, 2]
    x = np.full(len(y), np.nan)
    x[:3] = y[0]  # at rest before the record
    for n in range(d + 4, len(y)):
        m = n - d - 1
        x[m] = (y[n] - tr * y[n - 1] + det * y[n - 2] - b2 * x[m - 1] - b3 * x[m - 2]) / b1
    n0 = int(round(truth[0, 1] / dt))
    answered = np.round(state[np.searchsorted(state[:, 0], cmd[:, 0]) - 1, 1] / dt)
    counts, unmatched = {}, 0
    for m in range(5, len(y) - d - 1):
        n = m + n0
        lo, hi = np.searchsorted(answered, [n - 40, n + 2])
        if hi <= lo:
            continue
        err = np.abs(cmd[lo:hi, 2] - x[m])
        if err.min() > 1e-7:
            unmatched += 1
            continue
        if np.sum(err < 1e-9) > 1:
            continue  # the same value sent again: which one is not told
        lag = int(n - answered[lo + int(np.argmin(err))])
        counts[lag] = counts.get(lag, 0) + 1
    return {'period_s': dt, 'lags': dict(sorted(counts.items())), 'unmatched': unmatched}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('--rig', default='virtual', help='rig config the rig simulated')
    args = ap.parse_args()
    out = lags(args.bag, args.rig)
    total = sum(out['lags'].values())
    print(f"{args.bag}: {total} commands told apart, {out['unmatched']} periods unmatched")
    for lag, n in out['lags'].items():
        if n >= 0.001 * total:
            print(f'  acted {lag} period(s) after the sample it answered: {n} '
                  f'({100.0 * n / total:.1f} %)')


if __name__ == '__main__':
    main()
