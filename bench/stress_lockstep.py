"""Loop lockstep runs (``run.outcome.run``, as ``panto run``) under CPU load; catch stalls.

Each run gets its own ROS domain. A run counts as stalled when pantograph_sim reports
"not answering" and no "answering again" follows within ``--stall-s`` wall seconds;
then every node process is dumped with py-spy (when installed) before the run is
killed, and the whole output is kept in ``--logs``. Load: ``--hogs`` busy-loop
processes (``yes``-like, niced 0) run beside the loop for the whole stress. Not a test.

``--pingpong N`` instead runs N bare two-process exchanges (one WrenchStamped in
flight each way, the lockstep QoS, the chosen executor) and checks the executor's
wake-ups directly: when an answer is 0.2 s overdue, ping looks into its reader with
``take_pending`` (a sample there is a lost wake-up) and then re-sends; pong polls its
reader every 50 ms when idle and counts what it finds. Prints the counts.

    PYTHONPATH=. /work/venv/bin/python bench/stress_lockstep.py --runs 50 --hogs 3 \
        [--executor events|single] [--duration 5] [--record]
    PYTHONPATH=. /work/venv/bin/python bench/stress_lockstep.py --pingpong 200000 --hogs 3
"""

import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[1]


def hog():
    """Burn one CPU until killed."""
    while True:
        pass


def one_run(i, args, logdir, domain):
    from panto_ros.run import outcome as run_outcome
    from panto_ros.run.config import RunConfig
    from panto_ros.run.plan import plan_run
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PANTO_EXECUTOR=args.executor, OPENBLAS_NUM_THREADS='1')
    work = Path(tempfile.mkdtemp(prefix='stress_'))
    cfg = RunConfig(mode='lockstep', duration=args.duration, record=args.record,
                    bag=str(work / 'bag'))
    plan = plan_run(cfg, work / 'params')
    lines = []
    stop = threading.Event()
    stalled = []

    def watch(lnch):
        def loop():
            seen = 0
            while not stop.wait(0.2):
                text = '\n'.join(lines)
                bad = text.rfind('not answering')
                if bad > seen and text.find('answering again', bad) < 0 \
                        and text.find(' steps (', bad) < 0:  # the last step: finishing
                    first = time.monotonic()
                    while not stop.is_set() and time.monotonic() - first < args.stall_s:
                        time.sleep(0.2)
                        later = '\n'.join(lines)
                        if later.find('answering again', bad) >= 0 \
                                or later.find(' steps (', bad) >= 0:
                            break
                    else:
                        if not stop.is_set():
                            stalled.append(dump(i, lnch, logdir))
                            stop.set()
                            return
                    seen = bad
        threading.Thread(target=loop, daemon=True).start()

    t0 = time.monotonic()
    try:
        out = run_outcome.run(plan, timeout=args.timeout, echo=lines.append, log=lines.append,
                              stop=stop, handle_signals=False, on_start=watch, stop_timeout=3.0,
                              env=env)
    finally:
        stop.set()
    wall = time.monotonic() - t0
    text = '\n'.join(lines)
    code = out.exit_code
    name = f'run{i:03d}_{args.executor}_{"stall" if stalled else code}.log'
    (logdir / name).write_text(text + ''.join(stalled))
    shutil.rmtree(work, ignore_errors=True)
    steps_s = [ln for ln in text.splitlines() if 'steps/s' in ln]
    return code, bool(stalled), wall, text.count('not answering'), \
        (steps_s[-1] if steps_s else '')


def dump(i, lnch, logdir):
    out = [f'\n===== STALL in run {i}: py-spy dumps =====\n']
    spy = shutil.which('py-spy') or str(Path(sys.executable).parent / 'py-spy')
    for name, p in lnch.procs.items():
        out.append(f'--- {name} (pid {p.proc.pid}): {" ".join(p.spec.argv())}\n')
        if os.path.exists(spy):
            r = subprocess.run([spy, 'dump', '--native', '--pid', str(p.proc.pid)],
                               capture_output=True, text=True, timeout=60)
            out.append(r.stdout + r.stderr)
    return ''.join(out)


def _node(kind, name):
    import rclpy
    from rclpy.node import Node
    sys.path.insert(0, str(ROOT))
    from panto_ros.nodes.common import LOCKSTEP_QOS, make_executor
    os.environ['PANTO_EXECUTOR'] = kind
    rclpy.init()
    node = Node(name)
    ex = make_executor()
    ex.add_node(node)
    return rclpy, node, ex, LOCKSTEP_QOS


def pong(kind):
    """Echo ping to pong; poll the reader when idle; print the polled count at SIGTERM."""
    import signal

    from geometry_msgs.msg import WrenchStamped

    from panto_ros.nodes.common import take_pending
    rclpy, node, ex, qos = _node(kind, 'pong')
    pub = node.create_publisher(WrenchStamped, 'pong', qos)
    state = {'last': time.monotonic(), 'polled': 0, 'got': 0}

    def on_ping(m):
        state['last'] = time.monotonic()
        state['got'] += 1
        pub.publish(m)

    sub = node.create_subscription(WrenchStamped, 'ping', on_ping, qos)

    def poll():
        if time.monotonic() - state['last'] > 0.05:
            got, age = take_pending(sub, on_ping)
            state['polled'] += got
            if got:
                print(f'pong: took {got} ping(s) without an executor event, '
                      f'{age * 1e3:.0f} ms in the reader', flush=True)

    node.create_timer(0.05, poll)
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    while not stop:
        ex.spin_once(timeout_sec=0.1)
    print(f'pong: {state["got"]} pings, {state["polled"]} taken by the idle poll', flush=True)


def ping(kind, n):
    """Run ``n`` exchanges with a 0.2 s overdue check; print the counts."""
    from geometry_msgs.msg import WrenchStamped

    from panto_ros.nodes.common import take_pending
    rclpy, node, ex, qos = _node(kind, 'ping')
    pub = node.create_publisher(WrenchStamped, 'ping', qos)
    st = {'k': 0, 'sent': time.monotonic(), 'lost_wakeups': 0, 'resends': 0, 'dups': 0,
          'worst': 0.0}
    msg = WrenchStamped()

    def send():
        msg.header.stamp.nanosec = st['k'] % 1_000_000_000
        msg.header.stamp.sec = st['k'] // 1_000_000_000
        st['sent'] = time.monotonic()
        pub.publish(msg)

    def on_pong(m):
        if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec != st['k']:
            st['dups'] += 1
            return
        st['worst'] = max(st['worst'], time.monotonic() - st['sent'])
        st['k'] += 1
        if st['k'] < n:
            send()

    sub = node.create_subscription(WrenchStamped, 'pong', on_pong, qos)

    def overdue():
        if st['k'] < n and time.monotonic() - st['sent'] > 0.2:
            k = st['k']
            got, age = take_pending(sub, on_pong)
            if got and st['k'] > k:
                st['lost_wakeups'] += 1
                print(f'ping: exchange {k}: the answer was in the reader without an '
                      f'executor event, for {age * 1e3:.0f} ms', flush=True)
            else:
                st['resends'] += 1
                send()

    node.create_timer(0.05, overdue)
    end = time.monotonic() + 60
    while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) \
            and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    t0 = time.monotonic()
    send()
    while st['k'] < n:
        ex.spin_once(timeout_sec=0.1)
    wall = time.monotonic() - t0
    print(f'ping ({kind}): {n} exchanges in {wall:.1f} s ({n / wall:.0f}/s); lost wake-ups '
          f'{st["lost_wakeups"]}, re-sends {st["resends"]}, duplicate answers {st["dups"]}, '
          f'slowest answer {st["worst"] * 1e3:.0f} ms', flush=True)


def pingpong(args):
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONPATH=str(ROOT))
    base = [sys.executable, __file__, '--executor', args.executor]
    srv = subprocess.Popen(base + ['--role', 'pong'], env=env)
    try:
        return subprocess.run(base + ['--role', 'ping', '--pingpong', str(args.pingpong)],
                              env=env).returncode
    finally:
        srv.terminate()
        srv.wait(20)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument('--hogs', type=int, default=3)
    ap.add_argument('--executor', default='events', choices=('events', 'single'))
    ap.add_argument('--duration', type=float, default=5.0)
    ap.add_argument('--timeout', type=float, default=300.0)
    ap.add_argument('--stall-s', type=float, default=5.0)
    ap.add_argument('--record', action='store_true')
    ap.add_argument('--logs', default='/tmp/stress_logs')
    ap.add_argument('--pingpong', type=int, default=0, metavar='N')
    ap.add_argument('--role', choices=('ping', 'pong'))
    ap.add_argument('--domain', type=int, default=150, help='first ROS domain id')
    ap.add_argument('--span', type=int, default=30,
                    help='domain ids used in turn (all must stay <= 232)')
    args = ap.parse_args()
    if args.role == 'pong':
        return pong(args.executor)
    if args.role == 'ping':
        return ping(args.executor, args.pingpong)
    if args.domain + (1 if args.pingpong else args.span) - 1 > 232:
        ap.error('ROS domain ids above 232 do not map to valid ports')
    logdir = Path(args.logs)
    logdir.mkdir(parents=True, exist_ok=True)
    import multiprocessing
    import signal
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(3))  # run the finally below
    hogs = [multiprocessing.Process(target=hog, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    stalls = fails = 0
    if args.pingpong:
        try:
            return pingpong(args)
        finally:
            for h in hogs:
                h.terminate()
    try:
        for i in range(args.runs):
            code, stalled, wall, warned, rate = one_run(i, args, logdir,
                                                        args.domain + i % args.span)
            stalls += stalled
            fails += code != 0 and not stalled
            print(f'run {i}: exit {code} stalled {stalled} wall {wall:.1f} s, '
                  f'{warned} "not answering" lines; {rate.strip()[-90:]}', flush=True)
    finally:
        for h in hogs:
            h.terminate()
    print(f'{args.runs} runs ({args.executor}, {args.hogs} hogs, {args.duration} s): '
          f'{stalls} stalls, {fails} other failures', flush=True)
    return 1 if stalls else 0


if __name__ == '__main__':
    sys.exit(main())
