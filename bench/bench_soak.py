"""Soak run: the realtime HIL loop for minutes, all nodes, the FE catenary (issue 10).

Runs ``panto run --mode realtime`` (recorder included) for ``--duration`` seconds
(default 600 = 10 min) at ``--speed`` km/h (default 300: 50 km) on ``--catenary``
(default ``en50318_reference``, the FE line; it needs a line that repeats for that
distance), samples every node process's resident set size once a second, and prints:

- the pantograph_sim loop: tick jitter (wake-up lateness) p50/p99/max, overruns, tick
  work, the collections run in the slack, whether the pages were locked
  (targets: jitter p99 < 30 us, max < 1 ms, overruns < 0.05 %);
- the catenary's per-sample cost p50/p99/max (target p99 < 400 us with all nodes);
- lost samples: for each loop stream, the messages the bag holds against the ones the
  nodes sent (steps, the t0 sample and the re-sends; target: none lost);
- each node's RSS at the start (first sample after the loop closed) and at the end
  (last sample before pantograph_sim exited), and the growth (target < 20 MB).

Not a test: figures on a shared 2-core machine are pessimistic. Honours ROS_DOMAIN_ID.

    PYTHONPATH=. python bench/bench_soak.py [--duration 600] [--speed 300]
        [--catenary en50318_reference] [--priority 10] [--spin-us US] [--keep]
"""

import argparse
import json
import os
from pathlib import Path
import random
import shutil
import subprocess
import sys
import tempfile
import time

import yaml

ROOT = Path(__file__).resolve().parents[1]
NODES = ('pantograph_sim', 'catenary', 'quality_monitor', 'recorder')


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc's parent links)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                ppid = int(f.read().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def node_of(pid: int) -> str | None:
    """Return the panto_ros node a process runs (from its command line), or None."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            argv = f.read().split(b'\0')
    except OSError:
        return None
    for a in argv:
        if a.startswith(b'panto_ros.nodes.'):
            return a.decode().rsplit('.', 1)[1]
    return None


def rss_mb(pid: int) -> float | None:
    """Resident set size (MB) of ``pid``, None once it is gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def topic_counts(bag: Path) -> dict[str, int]:
    """Message count per topic from the bag's metadata.yaml."""
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count']}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=600.0)
    ap.add_argument('--speed', type=float, default=300.0)
    ap.add_argument('--catenary', default='en50318_reference')
    ap.add_argument('--pantograph', default='en50318_reference')
    ap.add_argument('--priority', type=int, default=10)
    ap.add_argument('--spin-us', type=float, default=None,
                    help="pantograph_sim's spin_us (default: its parameter file's)")
    ap.add_argument('--keep', action='store_true', help='keep the bag and reports')
    args = ap.parse_args()
    domain = os.environ.get('ROS_DOMAIN_ID') or str(random.randint(110, 200))
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               OPENBLAS_NUM_THREADS='1',
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    work = Path(tempfile.mkdtemp(prefix='bench_soak_'))
    bag = work / 'bag'
    line_report = work / 'line_report.json'
    cfg = work / 'run.yaml'
    params = {'catenary': {'report_path': str(line_report)}}
    if args.spin_us is not None:
        params['pantograph_sim'] = {'spin_us': args.spin_us}
    cfg.write_text(yaml.safe_dump({'realtime_priority': args.priority, 'params': params}))
    cmd = [sys.executable, '-m', 'panto_ros.cli', 'run', '--config', str(cfg), '--mode',
           'realtime', '--duration', str(args.duration), '--speed', str(args.speed),
           '--catenary', args.catenary, '--pantograph', args.pantograph,
           '--bag', str(bag)]
    log = open(work / 'run.log', 'w')
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    pids: dict[str, int] = {}
    first: dict[str, float] = {}
    last: dict[str, float] = {}
    peak: dict[str, float] = {}
    closed_at = None
    try:
        while proc.poll() is None:
            for pid in descendants(proc.pid):
                name = node_of(pid)
                if name and name not in pids:
                    pids[name] = pid
            text = (work / 'run.log').read_text()
            if closed_at is None and 'loop closed' in text:
                closed_at = time.monotonic()
            # pantograph_sim's closing line: the run is over, the processes wind down.
            ended = ' s simulated) in ' in text
            for name, pid in pids.items():
                mb = rss_mb(pid)
                if mb is None:
                    continue
                # "start": the first sample a few seconds after the loop closed (the
                # middleware's buffers and the first pages of the bag are in by then).
                if closed_at is not None and time.monotonic() - closed_at > 3.0:
                    first.setdefault(name, mb)
                    if not ended:
                        last[name] = mb
                peak[name] = max(peak.get(name, 0.0), mb)
            time.sleep(1.0)
    except KeyboardInterrupt:
        proc.send_signal(2)
        proc.wait()
    log.close()
    # 4: the run completed but its verdict is degraded (overruns, lost samples, ...):
    # the figures below are what this benchmark is for.
    if proc.returncode not in (0, 4):
        print((work / 'run.log').read_text()[-4000:])
        print(f'panto run exited {proc.returncode}')
        return 1
    loop = json.loads((bag / 'loop_report.json').read_text())
    line = json.loads(line_report.read_text()) if line_report.is_file() else {}
    counts = topic_counts(bag)
    report = json.loads((bag / 'quality_report.json').read_text())
    j, w = loop['jitter_us'], loop['tick_work_us']
    print(f'soak: {args.duration:g} s realtime at {args.speed:g} km/h on {args.catenary} '
          f'({args.speed / 3.6 * args.duration / 1000:.1f} km), all nodes, SCHED_FIFO '
          f'{args.priority or "off"}, load average {os.getloadavg()[0]:.1f}')
    print(f'  tick jitter: p50 {j["p50"]:.1f} us, p99 {j["p99"]:.1f} us, max {j["max"]:.0f} us '
          '(targets p99 < 30 us, max < 1 ms)')
    print(f'  overruns: {loop["overruns"]} of {loop["ticks"]} = '
          f'{100 * loop["overrun_rate"]:.3f} % (target < 0.05 %), slips {loop["slips"]}, '
          f'stale ticks {loop["stale_ticks"]}')
    print(f'  tick work: p50 {w["p50"]:.0f} us, p99 {w["p99"]:.0f} us, max {w["max"]:.0f} us; '
          f'{loop["gc_runs"]} collections in the slack (longest {loop["gc_max_us"]:.0f} us); '
          f'memory locked: {loop["memory_locked"]}; spin {loop["spin_us"]:g} us')
    if line:
        c, ph = line['step_us'], line['physics_us']
        print(f'  catenary step (sample in -> answers out): p50 {c["p50"]:.0f} us, p99 '
              f'{c["p99"]:.0f} us, max {c["max"]:.0f} us (target p99 < 400 us); the line model '
              f'alone p50 {ph["p50"]:.0f} us, p99 {ph["p99"]:.0f} us; {line["gaps"]} steps '
              f'bridged, {line["gc_runs"]} collections')
        if line.get('ahead_n'):   # the next step's force-free part, after the answer
            a = line['ahead_us']
            print(f'  catenary, solved ahead once the answer is out ({line["ahead_n"]} steps, '
                  f'off the loop\'s path, in the tick): p50 {a["p50"]:.0f} us, p99 '
                  f'{a["p99"]:.0f} us, max {a["max"]:.0f} us')
        if line.get('stages_us'):   # where the rest goes (the node's last 65 s)
            print('  catenary stages (p50 / p99 us): ' + ', '.join(
                f'{k} {v["p50"]:.0f} / {v["p99"]:.0f}' for k, v in line['stages_us'].items()))
    steps = loop['steps']
    expected = {
        '/contact_force': steps + 1 + loop['retransmits'],
        '/panhead/state': steps + 1,
        '/wire/excitation': steps + 1 + line.get('resent', 0) - line.get('gaps', 0),
        '/train/odometry': steps + line.get('resent', 0) - line.get('gaps', 0),
    }
    lost_total = 0
    for topic, want in expected.items():
        have = counts.get(topic, 0)
        lost_total += max(0, want - have)
        print(f'  {topic}: {have} in the bag, {want} sent, lost {max(0, want - have)}')
    print(f'  lost samples in all: {lost_total} (target 0); verdict of the run: '
          f'{report.get("verdict", "n/a")} (panto run exit {proc.returncode})')
    for name in NODES:
        if name in first:
            grow = last[name] - first[name]
            print(f'  RSS {name}: {first[name]:.1f} MB at the start, {last[name]:.1f} MB at '
                  f'the end, growth {grow:+.1f} MB (peak {peak[name]:.1f} MB; target < 20 MB)')
    if args.keep:
        print(f'  kept: {work}')
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
