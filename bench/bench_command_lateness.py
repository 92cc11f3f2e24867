"""Do late loop commands move the rig loop's fidelity? The batch loop with late commands.

The batch rig loop (physics/rig/loop.py ``run_loop``) as a realtime bridge runs it:
each command answers the newest sample and is dated one period later
(``command_lag`` 1: the rig's next tick), and virtual_rig takes at each tick the
newest command that has arrived by then. A command arrives in time for that tick,
or, with probability ``p`` (the fraction a realtime run measures from the rig's
command echo), one tick later (and is superseded if its successor arrived in time).
For each ``p``: the truth (panhead-segment force) against the pure simulation and the
reported force against the truth (s %, 20 Hz, the line's evaluation window), the
fraction of the commands that missed their tick, and the actuator watch's verdict
when it is fed the echoed commands (exact timing) and the sends. No DDS; not timed.

    python bench/bench_command_lateness.py [--p 0 0.1 0.2 0.35 0.5] [--seconds 25]

(``--seconds`` up to the end of the line: the simple line's 600 m at 250 km/h take
8.6 s, as ``panto run --rig virtual --duration 25`` runs them.)
"""

import argparse
import copy

import numpy as np

from panto_ros.config import load_catenary, load_pantograph, load_rig
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.rig.bridge import BridgeCore
from panto_ros.physics.rig.loop import (
    RigRun,
    errors_pct,
    newest_arrived,
    reference,
    summary,
    tare_and_close,
)
from panto_ros.physics.rig.plant import VirtualRig
from panto_ros.physics.rig.watch import ActuatorWatch, CommandLatency, report


def late_run(pantograph, catenary, rig, *, speed: float, p: float, seconds: float,
             dt: float = 1e-3, seed: int = 0, burst: int = 1, lag: int = 1) -> dict:
    """One realtime-like batch run with a fraction ``p`` of the commands a tick late.

    ``burst``: late commands come in runs of this mean length (a busy computer is
    late for several ticks in a row), at the same overall fraction. ``lag``: the tick
    after its sample a command in time acts from (1: realtime; 0: as in lockstep).
    """
    rng = np.random.default_rng(seed)
    contact = PenaltyContact()
    pantograph.set_speed(speed)
    virtual = VirtualRig(pantograph, rig, dt, seed=seed, contact=contact)
    model = copy.deepcopy(pantograph)
    core = BridgeCore(rig, dt, predictor='model', catenary=copy.deepcopy(catenary),
                      speed=speed, speed_ramp=0.0, contact=contact, pantograph=model,
                      command_lag=lag)
    echo_watch = ActuatorWatch(rig.actuator, dt)
    latency = CommandLatency(dt, lag)
    s, line, zw, vw = tare_and_close(core, virtual, pantograph, catenary, rig, contact,
                                     speed=speed, dt=dt)  # as run_loop
    n_steps = int(round(min(seconds, (catenary.length - 1.0) / speed) / dt))
    out = np.empty((n_steps, 7))
    inbox = []  # (arrival tick, answered sample, command)
    applied = s.z
    late_state = False
    for i in range(n_steps):
        u = core.on_wire(zw, vw, i, i)
        latency.sent(s.t, u)
        # A Markov chain of lateness with mean run length ``burst`` at fraction p.
        if late_state:
            late_state = rng.random() >= 1.0 / burst
        else:
            late_state = rng.random() < p / max(1e-12, (1.0 - p)) / burst
        inbox.append((i + lag + (1 if late_state else 0), i, u))
        # The period from tick i runs on the newest command that had arrived by it.
        u_read, inbox = newest_arrived(inbox, i)
        applied = applied if u_read is None else u_read
        s = virtual.step(applied)
        echo_watch.command(s.t - dt, applied)
        echo_watch.sample(s.t, s.z)
        latency.echo(s.t, applied)
        f = core.on_sample(s.t, s.load_cell, s.z, s.v)
        if core.phase == 'tripped':
            core.phase = 'running'
        core.sent(i + 1, f)
        zw, vw = line.advance(f)
        out[i] = (line.time, line.position, f, s.contact_force, zw, s.z, u)
    run = RigRun(time=out[:, 0], position=out[:, 1], force=out[:, 2], true_force=out[:, 3],
                 wire_z=out[:, 4], segment_z=out[:, 5], command=out[:, 6], dt=dt,
                 evaluation_window=catenary.evaluation_window())
    closed = core._closed_at
    return {'truth': summary(run.quality('true_force')), 'reported': summary(run.quality()),
            'distance': float(out[-1, 1]), 'latency': latency.as_dict(),
            'watch_sends': core.watch_report(),
            'watch_echo': report(echo_watch, None, closed, float(out[-1, 0]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--p', type=float, nargs='+', default=[0.0, 0.1, 0.2, 0.35, 0.5])
    ap.add_argument('--burst', type=int, default=1, help='mean run of late commands')
    ap.add_argument('--seconds', type=float, default=25.0)
    ap.add_argument('--lag', type=int, default=1, help='ticks after its sample a command '
                    'in time acts (1: realtime, 0: lockstep)')
    ap.add_argument('--rig', default='virtual')
    ap.add_argument('--catenary', default='simple')
    ap.add_argument('--pantograph', default='en50318_reference')
    ap.add_argument('--speed', type=float, default=250.0, help='km/h')
    args = ap.parse_args()
    rig = load_rig(args.rig)
    speed = args.speed / 3.6
    ref = None
    print(f'{args.rig}, {args.catenary}, {args.pantograph}, {args.speed:g} km/h, '
          f'{args.seconds:g} s, late runs of {args.burst}, command lag {args.lag}')
    print('| late p | missed | latency p50/p99/max ticks | truth s vs pure | reported s vs '
          'truth | watch, echo: delay / f_n | verdict | watch, sends: delay / f_n | '
          'verdict |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    for p in args.p:
        out = late_run(load_pantograph(args.pantograph), load_catenary(args.catenary), rig,
                       speed=speed, p=p, seconds=args.seconds, burst=args.burst,
                       lag=args.lag)
        if ref is None:
            ref = reference(load_pantograph(args.pantograph), load_catenary(args.catenary),
                            speed=speed, distance=out['distance'])
        tr = errors_pct(out['truth'], ref)
        rp = errors_pct(out['reported'], out['truth'])
        lat = out['latency']
        cells = []
        for key in ('watch_echo', 'watch_sends'):
            a = out[key]['actuator']
            cells.append(f"{a.get('median_delay_ms', float('nan')):.2f} ms / "
                         f"{a.get('median_natural_hz', float('nan')):.1f} Hz")
            cells.append('degraded' if out[key]['degraded_reasons'] else
                         ('note' if out[key]['notes'] else 'not degraded'))
        print(f"| {p:g} | {lat['late_fraction']:.1%} | {lat['p50_ticks']}/{lat['p99_ticks']}/"
              f"{lat['max_ticks']} | {tr['s']:+.2f} % | {rp['s']:+.2f} % | "
              + ' | '.join(cells) + ' |', flush=True)


if __name__ == '__main__':
    main()
