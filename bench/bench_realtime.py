"""Realtime loop at 1 kHz with all four nodes: overruns, tick jitter, loop delay.

Runs the loop as ``panto run --mode realtime`` does (``panto_ros.run.outcome.run``; recorder
included unless ``--no-record``) for
``--duration`` simulated = wall seconds (default 60; the train runs at a speed that
keeps it on the 600 m line) and prints, from pantograph_sim's loop report:

- overrun rate: ticks whose work ended after the next tick's deadline (target < 0.1 %);
- tick jitter: wake-up lateness against the absolute deadline, p50/p99/max (target
  p99 < 200 us);
- loop delay: contact_force published -> the wire/excitation of the same stamp
  received, p50/p99 (target p99 < 1 ms);
- ticks whose loop closed in time (the wire of the previous tick was there).

``--priority`` sets the SCHED_FIFO priority of the tick thread and the catenary
(0: normal scheduling). Not a test.

    PYTHONPATH=. /work/venv/bin/python bench/bench_realtime.py [--duration 60]
        [--priority 10] [--no-record]
"""

import argparse
import os
from pathlib import Path
import random
import sys
import tempfile

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from panto_ros.run import outcome as run_outcome  # noqa: E402 - the source tree first
from panto_ros.run.config import RunConfig  # noqa: E402
from panto_ros.run.plan import plan_run  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--priority', type=int, default=10)
    ap.add_argument('--no-record', action='store_true')
    args = ap.parse_args()
    # The caller's domain when set (shared machines give each user a block).
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID')
               or str(random.randint(110, 200)), OPENBLAS_NUM_THREADS='1')
    work = Path(tempfile.mkdtemp(prefix='bench_realtime_'))
    speed = min(250.0, 0.95 * 600 / args.duration * 3.6)
    cfg = RunConfig(mode='realtime', duration=args.duration, speed_kmh=speed,
                    bag=str(work / 'bag'), record=not args.no_record,
                    realtime_priority=args.priority)
    plan = plan_run(cfg, work / 'params')
    out = run_outcome.run(plan, timeout=args.duration + 300, echo=None, env=env)
    if not out.ok:
        print(out.outcome.value, out.messages, {n: t[-10:] for n, t in out.tails.items()})
        return 1
    loop = out.loop_report
    j, d = loop['jitter_us'], loop['loop_delay_us']
    nodes = 'four nodes' if not args.no_record else 'three nodes (no recorder)'
    print(f'realtime 1 kHz, {nodes}, {loop["ticks"]} ticks ({args.duration:g} s), '
          f'SCHED_FIFO {args.priority or "off"}, load average {os.getloadavg()[0]:.1f}:')
    print(f'  overruns: {loop["overruns"]} = {100 * loop["overrun_rate"]:.3f} % '
          f'(target < 0.1 %), slips {loop["slips"]}')
    print(f'  tick jitter: p50 {j["p50"]:.0f} us, p99 {j["p99"]:.0f} us, max {j["max"]:.0f} us '
          f'(target p99 < 200 us)')
    print(f'  loop delay contact_force -> wire/excitation: p50 {d["p50"]:.0f} us, '
          f'p99 {d["p99"]:.0f} us, max {d["max"]:.0f} us (target p99 < 1 ms)')
    print(f'  loop closed within the tick: {loop["closed_ticks"]} of {loop["ticks"]} '
          f'({100 * loop["closed_ticks"] / loop["ticks"]:.2f} %); stale (watchdog) ticks '
          f'{loop["stale_ticks"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
