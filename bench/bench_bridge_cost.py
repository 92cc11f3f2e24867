"""Per-sample cost of the rig bridge's work (issue 22, part 5): p99 < 300 us.

The batch lockstep procedure of physics/rig/loop.py (``session``: tare, approach,
settle, t0 handshake, then the closed loop) with ``command_lag=1``, the horizon of a
realtime bridge (delay + half a period + a period). Each closed-loop sample's calls
on BridgeCore are timed together, as the ``rig_bridge`` node makes them per sample:
``on_sample`` (force estimate, pantograph observer, watches, envelope), ``sent`` (the
shadow line's step) and ``on_wire`` (the prediction over the horizon and the command).
Prints p50, p99, max and mean (us) per line and predictor, and p99 over the target.
The collector is frozen after setup and runs as in a realtime node: automatic
collection off, the due young generation collected between samples
(loops.freeze_heap, loops.YoungCollector, which rig_bridge calls from its timer);
the process runs at SCHED_FIFO ``--priority`` (20, bench_latency's), as a realtime
bridge does (PANTO_RT_PRIORITY). A tripped run's samples count up to the trip.
Not a test; times things, so run it under the lock with bench_latency beside it:

    flock /tmp/panto_realtime.lock sh -c \
        'python bench/bench_latency.py --seconds 5; python bench/bench_bridge_cost.py'
    python bench/bench_bridge_cost.py --lines en50318_modal_window --predictors model \
        --profile      # where the time goes (cProfile over the closed-loop samples)
    python bench/bench_bridge_cost.py --stepped --parts   # against the Python steps

The compiled predictors (issue 22, part 5): the modal window's steps over the horizon
(ModalWindowCatenary.steps_ahead / step_compiled) and the model predictor's actuator
and pantograph over it (rig/kernels.py).
"""

import argparse
import copy
import cProfile
import gc
import os
import pstats
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from bench_latency import set_fifo  # noqa: E402 (this folder: run as a script)
import numpy as np  # noqa: E402

from panto_ros.config import load_catenary, load_pantograph, load_rig  # noqa: E402
from panto_ros.physics.rig import bridge, loop  # noqa: E402

TARGET_US = 300.0
SPEED = 250.0 / 3.6


def timed_core(took: list, profile=None, parts=None):
    """Return a BridgeCore subclass that times each closed-loop sample's calls into ``took``.

    ``parts``: a dict of lists that gets each call's own time (on_sample, sent, on_wire).
    """
    from panto_ros.nodes.loops import YoungCollector
    clock = time.perf_counter_ns
    collector = YoungCollector()
    collector.start()
    parts = {} if parts is None else parts
    for name in ('on_sample', 'sent', 'on_wire'):
        parts.setdefault(name, [])

    class Timed(bridge.BridgeCore):
        _open = False

        def on_sample(self, *a, **k):
            collector.collect()   # the node's supervision timer, between samples
            self._open = self.phase == 'running'
            if profile is not None and self._open:
                profile.enable()
            t = clock()
            out = super().on_sample(*a, **k)
            dt = clock() - t
            if profile is not None and self._open:
                profile.disable()
            if self._open:
                took.append(dt)
                parts['on_sample'].append(dt)
            return out

        def sent(self, step, force):
            if profile is not None and self._open:
                profile.enable()
            t = clock()
            super().sent(step, force)
            dt = clock() - t
            if profile is not None and self._open:
                profile.disable()
            if self._open and took:
                took[-1] += dt
                parts['sent'].append(dt)

        def on_wire(self, *a, **k):
            if profile is not None and self._open:
                profile.enable()
            t = clock()
            out = super().on_wire(*a, **k)
            dt = clock() - t
            if profile is not None and self._open:
                profile.disable()
            if self._open and took:
                took[-1] += dt
                parts['on_wire'].append(dt)
            return out

    return Timed


def measure(line: str, predictor: str, steps: int, catenaries: dict, profile=None,
            stepped: bool = False) -> dict:
    """Run one closed-loop session and return its per-sample cost (us) and forces.

    ``stepped``: without the compiled predictors (the Python steps they replace).
    """
    from panto_ros.physics.catenary.realtime import ModalWindowCatenary
    from panto_ros.physics.rig.compensation import PantographPredictor
    if line not in catenaries:
        catenaries[line] = load_catenary(line)
    cat = catenaries[line]
    took: list[int] = []
    parts: dict = {}
    saved = loop.BridgeCore, ModalWindowCatenary.prepare_steps, PantographPredictor._compiled
    loop.BridgeCore = timed_core(took, profile, parts)
    if stepped:
        ModalWindowCatenary.prepare_steps = lambda self, dt: False
        PantographPredictor._compiled = lambda self, steps, sub: None
    try:
        gc.collect()
        gc.freeze()
        r = loop.session(load_pantograph('en50318_reference'), copy.deepcopy(cat),
                         load_rig('virtual'), speed=SPEED, steps=steps, predictor=predictor,
                         line_copy=copy.deepcopy(cat), command_lag=1)
    finally:
        loop.BridgeCore, ModalWindowCatenary.prepare_steps, PantographPredictor._compiled = saved
        gc.enable()
        gc.unfreeze()
    us = np.array(took) / 1e3
    return {'us': us, 'force': r['force'], 'trip': r['trip'],
            'parts': {k: np.array(v) / 1e3 for k, v in parts.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--lines', default='simple,en50318_modal_window')
    ap.add_argument('--predictors', default='model,line,taylor')
    ap.add_argument('--steps', type=int, default=4000, help='closed-loop samples per run')
    ap.add_argument('--priority', type=int, default=20,
                    help="SCHED_FIFO priority, as a realtime bridge's (0: normal scheduling)")
    ap.add_argument('--stepped', action='store_true',
                    help='each case also without the compiled predictors (the Python steps '
                    'they replace), and the largest force difference between the two')
    ap.add_argument('--parts', action='store_true',
                    help="each call's own p50 and p99 (on_sample, sent, on_wire)")
    ap.add_argument('--profile', action='store_true',
                    help='profile the closed-loop calls (cProfile, top 25 by own time)')
    args = ap.parse_args()
    cats: dict = {}
    rig = load_rig('virtual')
    for line in args.lines.split(','):
        cats[line] = load_catenary(line)   # (seconds for the modal window's modes)
    how = set_fifo(args.priority)  # as bench_latency runs
    print(f'rig {rig.name!r} (shipped predictor {rig.predictor!r}), en50318_reference at '
          f'{SPEED * 3.6:g} km/h, command_lag 1, {args.steps} closed-loop samples a run, '
          f'{how}; target p99 < {TARGET_US:g} us')
    print(f'{"line":>22} {"predictor":>9} {"":>8} {"samples":>7} {"p50 us":>8} {"p99 us":>8} '
          f'{"max us":>8} {"mean us":>8} {"p99/target":>10}')
    for line in args.lines.split(','):
        for pred in args.predictors.split(','):
            prof = cProfile.Profile() if args.profile else None
            runs = {}
            for stepped in ((False, True) if args.stepped else (False,)):
                out = runs[stepped] = measure(line, pred, args.steps, cats, prof, stepped)
                us = out['us']
                p99 = np.percentile(us, 99)
                trip = '' if out['trip'] is None else f'  (tripped: {out["trip"]["code"]})'
                how = 'stepped' if stepped else 'compiled'
                print(f'{line:>22} {pred:>9} {how:>8} {us.size:7d} '
                      f'{np.percentile(us, 50):8.1f} {p99:8.1f} {us.max():8.0f} '
                      f'{us.mean():8.1f} {p99 / TARGET_US:10.2f}{trip}', flush=True)
                if args.parts:
                    print('    ' + ', '.join(f'{k} p50 {np.percentile(v, 50):.0f} / p99 '
                                             f'{np.percentile(v, 99):.0f} us'
                                             for k, v in out['parts'].items() if v.size))
            if args.stepped:
                # Up to a trip: an unstable loop (the line predictor here) grows round-off
                # without bound, and after it the runs park.
                n = min(runs[True]['us'].size, runs[False]['us'].size)
                ref = runs[True]['force'][:n]
                diff = np.abs(runs[False]['force'][:n] - ref)
                print(f'    contact_force over those {n} samples, compiled against stepped: '
                      f'max difference {diff.max():.2e} N ({diff.max() / np.abs(ref).max():.1e}'
                      ' of the largest)')
            if prof is not None:
                pstats.Stats(prof).sort_stats('tottime').print_stats(25)


if __name__ == '__main__':
    main()
