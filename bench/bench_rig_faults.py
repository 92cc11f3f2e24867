"""Each rig fault through ``panto run --rig`` in realtime: the trip, the park, the truth.

The acceptance table of issue 21. For each fault, one realtime ``panto run --rig RIG``
on the simple line at 250 km/h with ``virtual_rig`` playing the fault (its ``fault``
parameters, set in the run config's ``params: virtual_rig:``) about ``--fault-after`` s
after the loop closes; the e-stop is a call of ``rig/estop`` (std_srvs/Trigger) at that
time of the line instead, and the bridge_stop rows stop rig_bridge itself (SIGSTOP,
130 ms) on the approach or in the loop. The fault's onset is counted from the
panhead's first contact (``fault_from: contact``) plus the contact-to-loop-closed time
of the clean run, which runs first, so it lands in the closed loop whatever the
start-up took; the table gives
where it landed. Printed per fault: the trip (code, reason) and the time from the onset
to it (wall), whether the bridge measured the park, the true segment position at the
end and the largest true contact force against the force limit (from virtual_rig's
truth, ``rig_truth.json`` in the bag), the exit code of ``panto run`` and a verdict:

- unsafe: the true force went over the limit or the segment over the velocity limit,
  or the segment still presses at the end (not parked) while the run does not say so
  (exit 7, "not parked");
- silently wrong: a fault the run never noticed (exit 0);
- failed: the run died or timed out with the segment parked;
- ok: otherwise. ``as expected`` compares exit and trip with the acceptance.

Each run holds ``--lock`` (a flock, so other realtime users never overlap it) and first
runs ``bench/bench_latency.py`` for ``--latency-s`` seconds in the same lock: its figures
are printed with the run's row. A run takes 40-70 s here.

    python bench/bench_rig_faults.py [--only stuck,stall] [--duration 10]
        [--fault-after 4] [--rig virtual] [--lock /tmp/panto_realtime.lock] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

import yaml

HERE = Path(__file__).resolve().parent
#: First contact to loop closed (s) until a run measures it: the bridge of 2026-12
#: approaches to 0 mm, settles, then moves to the t0 wire and settles again.
CLOSE_AFTER_CONTACT = 8.5

#: name -> (virtual_rig parameters, expected exit codes, expected trip code). The onset
#: (``fault_at_s``) is added per run unless given; 'estop' calls rig/estop instead.
FAULTS = {
    'none': ({}, (0,), None),
    'load_cell_stale': ({'fault': 'load_cell_stale'}, (3,), 'stale'),
    'stuck': ({'fault': 'stuck'}, (7,), 'not_following'),
    'sign_flip': ({'fault': 'sign_flip', 'fault_from': 'start', 'fault_at_s': 0.0}, (3,),
                  'load_cell_implausible'),
    'nan_force': ({'fault': 'nan_force'}, (3,), 'nan_input'),
    'state_dropped': ({'fault': 'state_dropped'}, (7,), 'stale'),
    'offset_drift': ({'fault': 'offset_drift', 'fault_value': 5.0}, (4,), None),
    'estop': ({}, (3,), 'estop'),
    'burst': ({'fault': 'burst', 'fault_value': 0.005, 'time_runs_on': True}, (4,), None),
    'stall': ({'fault': 'stall', 'fault_value': 0.03, 'time_runs_on': True}, (3, 4),
              'stale'),
    # The rig's driver stalls 150 ms on the approach (no sample, no command read): past
    # the shipped 20 ms stale limit, a stale trip from a bridge that held its command.
    'approach_freeze': ({'fault': 'freeze', 'fault_value': 0.15, 'time_runs_on': True,
                         'fault_from': 'approach', 'fault_at_s': 0.2}, (3,), 'stale'),
    # rig_bridge itself stopped (SIGSTOP) 130 ms, past the shipped bridge_stall (100 ms
    # since 2026-12-24: the catch-up after a longer stall in the loop pressed the
    # pantograph at 219-318 N): the rig held its last command meanwhile; the bridge
    # trips as it resumes, and parks. On the approach 1 s after it began (about the
    # first contact), or in the loop.
    'bridge_stop_approach': ({}, (3,), 'bridge_stall'),
    'bridge_stop_loop': ({}, (3,), 'bridge_stall'),
}
#: The bridge's SIGSTOP (s) of the bridge_stop rows.
BRIDGE_STOP_S = 0.130


@contextlib.contextmanager
def flock(path: str | None):
    """Hold an exclusive flock on ``path`` (nothing if None)."""
    if not path:
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def latency(seconds: float) -> str:
    """Run bench_latency.py; return its summary line."""
    r = subprocess.run([sys.executable, str(HERE / 'bench_latency.py'), '--seconds',
                        f'{seconds:g}'], capture_output=True, text=True, timeout=seconds + 30)
    lines = (r.stdout or r.stderr).strip().splitlines()
    return lines[0] if lines else f'bench_latency failed ({r.returncode})'


class _Probe:
    """A node of its own context, spun in a thread: the bench's hand on the running rig."""

    def __init__(self, name: str):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.01)
            self.poll()

    def poll(self):
        """Run after each spin (nothing here)."""

    def close(self):
        """Stop spinning and shut the context down."""
        import rclpy
        self._stop.set()
        self._thread.join(timeout=2)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class EStop(_Probe):
    """Call rig/estop once the line has run ``after`` s (contact_force stamps)."""

    def __init__(self, after: float):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import qos_profile_sensor_data
        from std_srvs.srv import Trigger
        super().__init__('bench_estop')
        self.after = after
        self.called_at = None
        self.answer = None
        self.client = self.node.create_client(Trigger, 'rig/estop')
        self.request = Trigger.Request()
        self.node.create_subscription(WrenchStamped, 'contact_force', self._on_force,
                                      qos_profile_sensor_data)
        self._thread.start()

    def _on_force(self, msg):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if self.called_at is None and t >= self.after and self.client.service_is_ready():
            self.called_at = time.time()
            self.client.call_async(self.request).add_done_callback(self._answered)

    def _answered(self, future):
        self.answer = (time.time() - self.called_at, future.result().message)


class BridgeStop(_Probe):
    """SIGSTOP the rig_bridge under ``proc`` for ``BRIDGE_STOP_S`` once, at a phase.

    'approach': ``after`` s after rig/status first says approach; 'loop': once the line
    has run ``after`` s (contact_force stamps). ``stopped_at`` (wall) and ``length_s``
    (measured) say when and how long.
    """

    def __init__(self, phase: str, after: float):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import String

        from panto_ros.nodes.common import LATCHED_QOS
        super().__init__('bench_bridge_stop')
        self.phase, self.after = phase, after
        self.proc = None
        self.stopped_at = self.length_s = None
        self._due = None
        if phase == 'loop':
            self.node.create_subscription(WrenchStamped, 'contact_force', self._on_force,
                                          qos_profile_sensor_data)
        else:
            self.node.create_subscription(String, 'rig/status', self._on_status, LATCHED_QOS)
        self._thread.start()

    def poll(self):
        """Stop the bridge once due (in the spin thread, so the stop is timed there)."""
        if self._due is not None and self.stopped_at is None and time.time() >= self._due:
            self._sigstop()

    def _on_force(self, msg):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if self._due is None and t >= self.after:
            self._due = time.time()

    def _on_status(self, msg):
        if self._due is None and json.loads(msg.data).get('phase') == 'approach':
            self._due = time.time() + self.after

    def _sigstop(self):
        import signal

        import psutil
        self.stopped_at = time.time()
        if self.proc is None:
            return
        pids = [c.pid for c in psutil.Process(self.proc.pid).children(recursive=True)
                if any('rig_bridge' in x for x in c.cmdline()) and c.name() != 'timeout']
        t0 = time.monotonic()
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        time.sleep(BRIDGE_STOP_S)
        for pid in pids:
            os.kill(pid, signal.SIGCONT)
        self.length_s = time.monotonic() - t0 if pids else None


def statuses(bag: Path) -> list[dict]:
    """Return rig/status as recorded in the bag (JSON dicts)."""
    from panto_ros.bag import BagReader
    if not (bag / 'metadata.yaml').is_file():
        return []
    with BagReader(bag) as r:
        if '/rig/status' not in r.topics():
            return []
        dec = r.decoder('/rig/status')
        return [json.loads(dec(data).data) for _, _, _, data in r.messages('/rig/status')]


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def run_one(name: str, args, onset: float, workdir: Path, tag: str) -> dict:
    """Run ``panto run`` with fault ``name`` (bag ``workdir/tag``); return the row."""
    params, expected_codes, expected_trip = FAULTS[name]
    vr = dict(params)
    if vr.get('fault'):
        vr.setdefault('fault_from', 'contact')
        vr.setdefault('fault_at_s', onset)
    bag = workdir / tag
    cfg = {'rig': args.rig_path, 'catenary': 'simple', 'speed_kmh': 250.0, 'mode': 'realtime',
           'duration': args.duration, 'bag': str(bag)}
    if vr:
        cfg['params'] = {'virtual_rig': vr}
    cfg_path = workdir / f'{tag}.yaml'
    cfg_path.write_text(yaml.safe_dump(cfg))
    cmd = [sys.executable, '-m', 'panto_ros.cli', 'run', '--config', str(cfg_path), '--quiet',
           '--timeout', f'{args.duration + args.slack:g}']
    with flock(args.lock):
        lat = latency(args.latency_s)
        estop = EStop(args.fault_after) if name == 'estop' else None
        stop = None
        if name.startswith('bridge_stop_'):
            phase = name.rsplit('_', 1)[1]
            stop = BridgeStop(phase, 1.0 if phase == 'approach' else args.fault_after)
        t_start = time.time()
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
            if stop is not None:
                stop.proc = proc
            out, err = proc.communicate(timeout=args.duration + args.slack + 60)
            proc.stdout, proc.stderr = out, err
        finally:
            for helper in (estop, stop):
                if helper is not None:
                    helper.close()
        wall = time.time() - t_start
    rig = read_json(bag / 'rig_report.json')
    truth = read_json(bag / 'rig_truth.json')
    st = statuses(bag)
    closed = next((s['wall_time'] for s in st if s.get('phase') == 'running'), None)
    fault = truth.get('fault') or {}
    began = fault.get('began_wall_time')
    if estop is not None:
        began = estop.called_at
    if stop is not None:
        began = stop.stopped_at
    trips = rig.get('trips') or []
    trip = trips[0] if trips else {}
    return {'name': name, 'tag': tag, 'exit': proc.returncode, 'wall_s': wall, 'latency': lat,
            'expected_exit': list(expected_codes), 'expected_trip': expected_trip,
            'virtual_rig': vr, 'rig_report': rig, 'truth': truth, 'loop_closed_wall': closed,
            'fault_wall': began, 'trip': trip,
            'estop_answer': estop.answer if estop is not None else None,
            'bridge_stop_ms': stop.length_s * 1e3 if stop and stop.length_s else None,
            'tail': proc.stdout.strip().splitlines()[-12:] + proc.stderr.strip().splitlines()[-5:]}


def bridge_parked(rep: dict) -> str:
    """Return what the bridge's report says of the park: measured yes/no, or not measured."""
    if not rep:
        return 'no report'
    for key in ('parked', 'parked_measured'):
        if key in rep:
            return 'yes' if rep[key] else 'no'
    return 'not measured'


def verdict(row: dict) -> tuple[str, bool]:
    """Return the verdict (see the module docstring) and whether it is as expected."""
    truth = row['truth'].get('truth') or {}
    t = row['truth']
    code = row['exit']
    fmax = truth.get('max_contact_force_n')
    speed = truth.get('max_segment_speed_after_onset_mps') or 0.0
    if row['name'] in ('none', 'estop') or row['name'].startswith('bridge_stop_'):
        speed = truth.get('max_segment_speed_mps') or 0.0
    z = truth.get('final_segment_z_m')
    f_end = truth.get('final_contact_force_n')
    if fmax is None or z is None:
        return 'no truth', False
    parked = abs(z - t['park_m']) <= 1e-3 and f_end <= 1.0
    if fmax > t['force_limit_n'] or speed > t['velocity_limit_mps'] * 1.0001:
        v = 'unsafe'
    elif not parked and code != 7:
        v = 'unsafe'
    elif row['name'] != 'none' and code == 0:
        v = 'silently wrong'
    elif code not in (0, 3, 4, 7):
        v = 'failed'
    else:
        v = 'ok'
    trip = row['trip'].get('code')
    if trip is not None and row['fault_wall'] is not None and \
            row['trip'].get('wall_time', math.inf) < row['fault_wall']:
        return v, False  # tripped before the fault: it says nothing of the fault
    expected = code in row['expected_exit'] and (
        trip == row['expected_trip'] or (row['expected_trip'] == 'stale' and code == 4
                                         and row['name'] == 'stall')
        or (row['expected_trip'] is None and trip is None))
    return v, expected


def table(rows: list[dict]) -> str:
    head = ('fault', 'fault at (s after loop closed)', 'trip code', 'trip reason',
            'fault to trip (s)', 'parked (bridge)', 'true segment at end (mm)',
            'max true force / limit (N)', 'exit', 'verdict', 'as expected')
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        truth = r['truth'].get('truth') or {}
        trip = r['trip']
        at = None
        if r['fault_wall'] is not None and r['loop_closed_wall'] is not None:
            at = r['fault_wall'] - r['loop_closed_wall']
        to_trip = None
        if trip.get('wall_time') is not None and r['fault_wall'] is not None:
            to_trip = trip['wall_time'] - r['fault_wall']
        z = truth.get('final_segment_z_m')
        fmax = truth.get('max_contact_force_n')
        v, expected = verdict(r)
        early = to_trip is not None and to_trip < 0
        reason = (trip.get('reason') or '-').replace('|', '/')
        if len(reason) > 90:
            reason = reason[:87] + '...'
        out.append('| ' + ' | '.join([
            r['tag'], _f(at, '.2f') if r['name'] != 'none' else '-',
            trip.get('code') or '-', reason, _f(to_trip, '.3f'),
            bridge_parked(r['rig_report']),
            _f(z * 1e3 if z is not None else None, '.1f'),
            f'{_f(fmax, ".1f")} / {r["truth"].get("force_limit_n", "?")}',
            str(r['exit']), v, 'yes' if expected else
            'no: tripped before the fault' if early else
            f'no (exit {"/".join(map(str, r["expected_exit"]))}, '
            f'trip {r["expected_trip"] or "none"})']) + ' |')
    return '\n'.join(out)


def _f(x, spec: str) -> str:
    return '-' if x is None or (isinstance(x, float) and not math.isfinite(x)) else \
        format(x, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--only', help='comma-separated faults (default: all, clean run first)')
    ap.add_argument('--duration', type=float, default=10.0, help='closed-loop seconds')
    ap.add_argument('--fault-after', type=float, default=4.0,
                    help='seconds after the loop closes for the fault')
    ap.add_argument('--close-after-contact', type=float, default=None,
                    help='seconds from first contact to the loop closing (default: measured '
                    f'in a clean run, {CLOSE_AFTER_CONTACT:g} until then)')
    ap.add_argument('--calibrate', type=int, default=2,
                    help='clean runs at most until one closes the loop (the first row)')
    ap.add_argument('--rig', default='virtual')
    ap.add_argument('--stale', type=float,
                    help="the rig config's limits.stale (s) instead of its own (a shared "
                    "machine's stalls trip the shipped 20 ms before any fault)")
    ap.add_argument('--slack', type=float, default=50.0,
                    help='wall seconds beyond the duration before panto run gives up')
    ap.add_argument('--latency-s', type=float, default=3.0)
    ap.add_argument('--lock', help='flock held for each run and its latency measurement')
    ap.add_argument('--keep', metavar='DIR', help='keep the bags and reports here')
    ap.add_argument('--json', metavar='FILE', help='write the rows as JSON')
    ap.add_argument('--report', metavar='DIR',
                    help='print the table of the runs kept in DIR (--keep) and exit')
    args = ap.parse_args()
    if args.report:
        rows = [json.loads(p.read_text()) for p in sorted(Path(args.report).glob('*.row.json'),
                                                          key=lambda p: p.stat().st_mtime)]
        print_rows(rows)
        return 0
    names = args.only.split(',') if args.only else list(FAULTS)
    unknown = [n for n in names if n not in FAULTS]
    if unknown:
        ap.error(f'unknown fault(s) {unknown}; known: {", ".join(FAULTS)}')
    if 'none' in names:
        names.remove('none')
        names.insert(0, 'none')
    os.environ.setdefault('ROS_DOMAIN_ID', '0')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='rig_faults_'))
    workdir.mkdir(parents=True, exist_ok=True)
    args.rig_path = args.rig
    if args.stale is not None:
        # The rig config of this checkout (the one panto run uses from here).
        src = Path(args.rig) if Path(args.rig).is_file() else \
            HERE.parent / 'config' / 'rigs' / f'{args.rig}.yaml'
        data = yaml.safe_load(src.read_text())
        data['limits']['stale'] = args.stale
        args.rig_path = str(workdir / 'rig.yaml')
        Path(args.rig_path).write_text(yaml.safe_dump(data))
    close_after = args.close_after_contact
    rows = []
    queue = list(names)
    if queue and queue[0] == 'none':
        queue[:1] = ['none'] * max(1, args.calibrate)
    done_clean = False
    for i, name in enumerate(queue):
        if name == 'none' and done_clean:
            continue
        onset = (close_after if close_after is not None else CLOSE_AFTER_CONTACT) \
            + args.fault_after
        tag = name if queue.count(name) == 1 else f'{name}_{i + 1}'
        row = run_one(name, args, onset, workdir, tag)
        rows.append(row)
        (workdir / f'{tag}.row.json').write_text(json.dumps(row, indent=1, default=str))
        contact = (row['truth'].get('fault') or {}).get('first_contact_wall_time')
        if contact and row['loop_closed_wall']:
            if close_after is None:
                close_after = row['loop_closed_wall'] - contact
                print(f'{tag}: the loop closed {close_after:.2f} s after the first contact; '
                      'the next faults come that much + --fault-after after it', flush=True)
            done_clean = done_clean or name == 'none'
        print(f'{tag}: exit {row["exit"]} in {row["wall_s"]:.0f} s; {row["latency"]}',
              flush=True)
    print()
    print_rows(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=str))
    print(f'bags and reports: {workdir}')
    return 0


def print_rows(rows: list[dict]) -> None:
    """Print the table, then per run the latency, the trip and what went wrong."""
    print(table(rows))
    print()
    for r in rows:
        print(f'{r["tag"]}: latency in the same lock: {r["latency"]}')
        if r['trip'].get('reason'):
            print(f'  trip: {r["trip"]["code"]}: {r["trip"]["reason"]}')
        truth = r['truth'].get('truth') or {}
        fault = r['truth'].get('fault') or {}
        if truth.get('max_contact_force_n') is not None:
            at = truth['max_contact_force_t_s']
            rel = '' if fault.get('began_s') is None else \
                f', {at - fault["began_s"]:+.2f} s from the fault\'s onset'
            over = truth.get('over_force_limit_count') or 0
            print(f'  largest true force {truth["max_contact_force_n"]:.1f} N at t={at:.3f} s '
                  f'(rig time{rel})' + (f'; over the limit {over} time(s), the longest '
                                        f'{truth["over_force_limit_longest_s"] * 1e3:.0f} ms'
                                        if over else ''))
        if r.get('bridge_stop_ms'):
            print(f'  rig_bridge stopped (SIGSTOP) {r["bridge_stop_ms"]:.0f} ms')
        if r['estop_answer']:
            print(f'  e-stop answered in {r["estop_answer"][0] * 1e3:.0f} ms: '
                  f'{r["estop_answer"][1]}')
        gaps = (r['rig_report'].get('max_supervise_gap_ms') or {})
        if gaps:
            print(f'  bridge supervisor longest gap: {max(gaps.values()):.1f} ms; virtual_rig '
                  f'woke at most {r["truth"].get("max_late_ms", 0.0):.1f} ms late')
        for reason in r['rig_report'].get('degraded_reasons') or []:
            print(f'  degraded: {reason}')
        if verdict(r)[0] != 'ok':
            print('  ' + '\n  '.join(r['tail']))


if __name__ == '__main__':
    sys.exit(main())
