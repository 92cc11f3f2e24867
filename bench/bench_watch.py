"""Sensitivity of s to the bridge's model errors, and what the model watch sees (issue 22).

The batch rig loop (physics/rig/loop.py, no DDS) on ``simple`` at 250 km/h with the
``model`` predictor; the rig simulated (``true_rig``) has the actuator of the
independent emulator of issue 22 (3 ms, 55 Hz, damping 0.6) and the pantograph
``en50318_reference``. Each row tells the bridge one thing wrong: the actuator's delay
or natural frequency, or one parameter of its pantograph model. It prints truth s
against the pure simulation, the reported s against the truth, the watch's estimates
(delay and natural-frequency error, pantograph-model force error against s) and the
verdict the watch gives (panto_ros/physics/rig/watch.py). The bounds in watch.py and
the table in docs/rig.md ("Watching the models") come from this. Not a test.

    python bench/bench_watch.py [--rows delay,natural,pantograph] [--json FILE]
    python bench/bench_watch.py --cost   # the watch's per-sample cost (hold the lock)

``--cost`` replays one run's commands and segment positions into a fresh watch and
times each sample's calls (the actuator watch, with its fit every 0.5 s, and the
pantograph watch): p50, p99, max and the mean (the amortised cost), and the fits alone.
"""

import argparse
import json
import time

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics.rig import loop

SPEED = 250.0 / 3.6
TRUE = {'delay': 3e-3, 'natural_hz': 55.0, 'damping': 0.6}
ROWS = {
    'delay': [('delay', d) for d in (-1.0, -0.5, -0.25, -0.15, -0.1, 0.1, 0.15, 0.25, 0.5,
                                     1.0)],
    'natural': [('natural', p) for p in (-20.0, -10.0, -5.0, -3.0, -2.0, 2.0, 3.0, 5.0, 10.0,
                                         20.0)],
    'pantograph': [('head mass', p) for p in (-30.0, -15.0, -5.0, 5.0, 15.0, 30.0)]
    + [('head stiffness', p) for p in (-30.0, -20.0, -10.0, 10.0)]
    + [('frame damping', 100.0), ('combined', 15.0), ('combined', 30.0)],
}
#: The pantograph model's parameters (en50318_reference) and the combination of issue 22:
#: head mass +, head stiffness -, frame damping x2.
KEYS = {'head mass': ('masses.1', 7.2), 'head stiffness': ('stiffness.1', 4200.0),
        'frame damping': ('damping.0', 90.0)}


def overrides(kind: str, amount: float) -> dict:
    """Return the pantograph model's overrides for a row."""
    if kind == 'combined':
        return {'masses.1': 7.2 * (1 + amount / 100), 'stiffness.1': 4200.0 * (1 - amount / 100),
                'damping.0': 180.0}
    key, base = KEYS[kind]
    return {key: base * (1 + amount / 100)}


def case(kind: str, amount: float) -> dict:
    """Run one row: the bridge told ``kind`` off by ``amount`` (ms or %)."""
    rig = load_rig('virtual').with_actuator(**TRUE)
    told, model = rig, None
    if kind == 'delay':
        told = rig.with_actuator(delay=TRUE['delay'] + amount * 1e-3)
    elif kind == 'natural':
        told = rig.with_actuator(natural_hz=TRUE['natural_hz'] * (1 + amount / 100))
    elif kind != 'exact':
        model = load_pantograph('en50318_reference', overrides(kind, amount))
    t = time.perf_counter()
    run = loop.run_loop(load_pantograph('en50318_reference'), load_catenary('simple'), told,
                        speed=SPEED, predictor='model', line_copy=load_catenary('simple'),
                        true_rig=rig, pantograph_model=model)
    took = time.perf_counter() - t
    truth, rep = loop.summary(run.quality('true_force')), loop.summary(run.quality())
    w = run.extra.get('watch') or {}
    return {'kind': kind, 'amount': amount, 'truth': truth, 'reported': rep,
            'watch': w, 'seconds': took}


def cost() -> None:
    """Print the watch's per-sample cost on one run's record (exact rig)."""
    import numpy as np

    from panto_ros.physics.rig.watch import ActuatorWatch, PantographWatch
    rig = load_rig('virtual').with_actuator(**TRUE)
    run = loop.run_loop(load_pantograph('en50318_reference'), load_catenary('simple'), rig,
                        speed=SPEED, predictor='model', line_copy=load_catenary('simple'))
    dt = run.dt
    # Python floats, as the bridge takes them (numpy scalars cost several times more).
    t, z, u, f = (a.tolist() for a in (run.time, run.segment_z, run.command, run.force))
    w, p = ActuatorWatch(rig.actuator, dt), PantographWatch(dt)
    took, cpu, fits = [], [], []
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    # RigRun: segment_z[k] is measured at time[k], after command[k], which answered
    # the sample before (time[k] - dt); command[k + 1] answers this one.
    w.command(t[0] - dt, u[0])
    for k in range(len(t) - 1):
        c, a = cpu_clock(), clock()
        fitted = w.sample(t[k], z[k])
        w.command(t[k], u[k + 1])
        p.sample(0.01 * f[k], f[k])
        b, d = clock(), cpu_clock()
        took.append(b - a)
        cpu.append(d - c)
        if fitted:
            fits.append(b - a)
    us = np.array(took) / 1e3
    print(f'watch per sample over {len(us)} samples: p50 {np.percentile(us, 50):.1f} us, '
          f'p99 {np.percentile(us, 99):.1f} us, max {us.max():.0f} us, mean (amortised) '
          f'{us.mean():.1f} us; {len(fits)} Gauss-Newton steps: median '
          f'{np.median(fits) / 1e3:.0f} us, max {max(fits) / 1e3:.0f} us; fitted '
          f'{w.delay * 1e3:.3f} ms {w.natural_hz:.2f} Hz')
    us = np.array(cpu) / 1e3
    print(f'  the same in thread CPU time (without preemption): p50 '
          f'{np.percentile(us, 50):.1f} us, p99 {np.percentile(us, 99):.1f} us, max '
          f'{us.max():.0f} us, mean {us.mean():.1f} us')


def bridge_cost() -> None:
    """Print BridgeCore's per-sample cost (on_sample + on_wire) with and without the watch."""
    import numpy as np

    from panto_ros.physics.rig import bridge
    took = []

    class Timed(bridge.BridgeCore):
        def on_sample(self, *a, **k):
            t = time.perf_counter_ns()
            out = super().on_sample(*a, **k)
            took.append(time.perf_counter_ns() - t)
            return out

        def on_wire(self, *a, **k):
            t = time.perf_counter_ns()
            out = super().on_wire(*a, **k)
            took[-1:] = [(took[-1] if took else 0) + time.perf_counter_ns() - t]
            return out

    rig = load_rig('virtual').with_actuator(**TRUE)
    saved = loop.BridgeCore
    loop.BridgeCore = Timed
    try:
        for watched in (True, False):
            took.clear()
            if not watched:
                Timed.watch_report = lambda self: {}
                Timed.actuator_watch = property(lambda self: _Off(),
                                                lambda self, v: None)
                Timed.pantograph_watch = property(lambda self: _Off(), lambda self, v: None)
            loop.run_loop(load_pantograph('en50318_reference'), load_catenary('simple'), rig,
                          speed=SPEED, predictor='model', line_copy=load_catenary('simple'))
            us = np.array(took[-8000:]) / 1e3
            print(f'BridgeCore per sample (on_sample + on_wire, model predictor, simple), '
                  f'{"with" if watched else "without"} the watch: p50 '
                  f'{np.percentile(us, 50):.0f} us, p99 {np.percentile(us, 99):.0f} us, mean '
                  f'{us.mean():.0f} us')
    finally:
        loop.BridgeCore = saved


class _Off:
    """A watch that does nothing (the bridge's cost without it)."""

    fits = 0

    def reset(self):
        pass

    def sample(self, *args):
        return False

    def command(self, at, u):
        pass


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rows', default='delay,natural,pantograph')
    ap.add_argument('--json', default='')
    ap.add_argument('--cost', action='store_true')
    args = ap.parse_args()
    if args.cost:
        cost()
        bridge_cost()
        return
    ref = loop.reference(load_pantograph('en50318_reference'), load_catenary('simple'),
                         speed=SPEED)
    rows = [('exact', 0.0)] + [r for k in args.rows.split(',') for r in ROWS[k]]
    out = []
    print('| bridge told | truth s vs pure | reported s vs truth | delay error seen | '
          'natural error seen | pantograph error / s | verdict |')
    print('| --- | --- | --- | --- | --- | --- | --- |')
    for kind, amount in rows:
        r = case(kind, amount)
        r['truth_s_pct'] = 100 * (r['truth']['s'] - ref['s']) / ref['s']
        r['reported_s_pct'] = 100 * (r['reported']['s'] - r['truth']['s']) / r['truth']['s']
        out.append(r)
        a = r['watch'].get('actuator') or {}
        p = r['watch'].get('pantograph') or {}
        unit = 'ms' if kind == 'delay' else '%'
        name = 'exact' if kind == 'exact' else f'{kind} {amount:+g} {unit}'
        if kind == 'combined':
            name = f'head mass +{amount:g} %, head stiffness -{amount:g} %, frame damping x2'
        rel = p.get('relative_error')
        why = [x.split(':')[0] for x in r['watch'].get('degraded_reasons') or []]
        verdict = ('degraded (' + ', '.join(sorted(set(why))) + ')') if why else 'not degraded'
        print(f'| {name} | {r["truth_s_pct"]:+.1f} % | {r["reported_s_pct"]:+.1f} % | '
              f'{a.get("delay_error_ms", float("nan")):+.2f} ms | '
              f'{100 * a.get("natural_error", float("nan")):+.1f} % | '
              f'{"-" if rel is None else f"{100 * rel:.1f} %"} | {verdict} |', flush=True)
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump({'reference': ref, 'rows': out}, fh, indent=1, default=float)


if __name__ == '__main__':
    main()
