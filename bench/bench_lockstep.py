"""Lockstep throughput of the whole loop beside the DDS round-trip limit, same run.

1. A bare two-process rclpy ping-pong (one WrenchStamped in flight, reliable keep-last,
   the lockstep QoS) for ``--exchanges``, with the classic SingleThreadedExecutor and
   with the EventsExecutor the nodes use: exchanges per wall second. One lockstep step
   needs one such round trip (contact_force out, wire/excitation back), so this is
   the practical limit.
2. A lockstep run as ``panto run --mode lockstep`` does it (``panto_ros.run.outcome.run``),
   all four nodes (recorder included unless ``--no-record``), for ``--duration``
   simulated seconds: steps per wall second from pantograph_sim's loop report (first
   step to last, startup excluded).

3. The events-executor ping-pong again with two more processes listening to both
   topics, as the monitor and the recorder listen to the loop's streams: the fan-out
   the loop pays on every message.

Prints all and the ratios (issue 3 and 10 target: >= 70 % of the single-executor
ping-pong). Not a test.

    PYTHONPATH=. /work/venv/bin/python bench/bench_lockstep.py [--duration 8]
        [--exchanges 5000] [--no-record]
"""

import argparse
import os
from pathlib import Path
import random
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from panto_ros.run import outcome as run_outcome  # noqa: E402 - the source tree first
from panto_ros.run.config import RunConfig  # noqa: E402
from panto_ros.run.plan import plan_run  # noqa: E402


def _qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _executor(kind):
    import rclpy.executors
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return rclpy.executors.SingleThreadedExecutor()


def pong(kind):
    """Echo ping to pong until SIGINT."""
    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    rclpy.init()
    node = Node('pong')
    pub = node.create_publisher(WrenchStamped, 'pong', _qos())
    node.create_subscription(WrenchStamped, 'ping', pub.publish, _qos())
    ex = _executor(kind)
    ex.add_node(node)
    try:
        # spin_once in a loop: the experimental EventsExecutor's spin() does not return
        # when SIGINT shuts the context down (rclpy 7.1.6), and then busy-loops.
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def listener(kind):
    """Listen to ping and pong until SIGINT (what the monitor and recorder add)."""
    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    rclpy.init()
    node = Node('listener')
    for topic in ('ping', 'pong'):
        node.create_subscription(WrenchStamped, topic, lambda m: None, _qos())
    ex = _executor(kind)
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def ping(kind, n, listeners=0):
    """Run ``n`` exchanges; return exchanges per second."""
    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.node import Node
    rclpy.init()
    node = Node('ping')
    pub = node.create_publisher(WrenchStamped, 'ping', _qos())
    state = {'got': 0}
    msg = WrenchStamped()

    def on_pong(m):
        state['got'] += 1
        if state['got'] < n:
            pub.publish(msg)

    sub = node.create_subscription(WrenchStamped, 'pong', on_pong, _qos())
    ex = _executor(kind)
    ex.add_node(node)
    end = time.monotonic() + 30
    while (pub.get_subscription_count() < 1 + listeners or sub.get_publisher_count() < 1
           or node.count_subscribers('pong') < 1 + listeners) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    # The reverse direction may match a moment later: prime until an echo comes back.
    while state['got'] == 0 and time.monotonic() < end:
        pub.publish(msg)
        ex.spin_once(timeout_sec=0.2)
    state['got'] = 0
    t0 = time.perf_counter()
    pub.publish(msg)
    while state['got'] < n and time.monotonic() < end + 120:
        ex.spin_once(timeout_sec=0.5)
    rate = state['got'] / (time.perf_counter() - t0)
    node.destroy_node()
    rclpy.try_shutdown()
    return rate


def pingpong(kind, n, env, listeners=0):
    procs = [subprocess.Popen([sys.executable, __file__, '--role', 'listener', '--executor',
                               kind], env=env) for _ in range(listeners)]
    procs.append(subprocess.Popen([sys.executable, __file__, '--role', 'pong', '--executor',
                                   kind], env=env))
    try:
        out = subprocess.run([sys.executable, __file__, '--role', 'ping', '--executor', kind,
                              '--exchanges', str(n), '--listeners', str(listeners)], env=env,
                             capture_output=True, text=True, timeout=300)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        for srv in procs:
            srv.send_signal(2)
        for srv in procs:
            try:
                srv.wait(10)
            except subprocess.TimeoutExpired:
                srv.kill()
                srv.wait()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=8.0)
    ap.add_argument('--exchanges', type=int, default=5000)
    ap.add_argument('--no-record', action='store_true')
    ap.add_argument('--role', choices=('ping', 'pong', 'listener'))
    ap.add_argument('--listeners', type=int, default=0)
    ap.add_argument('--executor', default='events')
    args = ap.parse_args()
    if args.role == 'pong':
        return pong(args.executor)
    if args.role == 'listener':
        return listener(args.executor)
    if args.role == 'ping':
        print(f'{ping(args.executor, args.exchanges, args.listeners):.1f}')
        return 0
    # The caller's domain when set (shared machines give each user a block).
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID')
               or str(random.randint(110, 200)),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', OPENBLAS_NUM_THREADS='1',
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    limits = {kind: pingpong(kind, args.exchanges, env) for kind in ('single', 'events')}
    # The loop's own fan-out: every loop message also reaches the monitor and the
    # recorder, and each matched reliable reader costs the writer about 45 us per
    # sample here (bench figure in the README): the same exchange with two listeners.
    limits['events executor, 2 listeners'] = pingpong('events', args.exchanges, env,
                                                      listeners=2)
    limits = {k if ',' in k else f'{k} executor': v for k, v in limits.items()}
    for kind, rate in limits.items():
        print(f'ping-pong ({kind}): {rate:,.0f} exchanges/s')
    work = Path(tempfile.mkdtemp(prefix='bench_lockstep_'))
    cfg = RunConfig(mode='lockstep', duration=args.duration, bag=str(work / 'bag'),
                    record=not args.no_record,
                    speed_kmh=min(250.0, 0.9 * 600 / args.duration * 3.6))
    out = run_outcome.run(plan_run(cfg, work / 'params'), timeout=1200, echo=None,
                          env=env)
    if not out.ok:
        print(out.outcome.value, out.messages, {n: t[-10:] for n, t in out.tails.items()})
        return 1
    loop = out.loop_report
    rate = loop['steps_per_wall_s']
    nodes = 'four nodes' if not args.no_record else 'three nodes (no recorder)'
    print(f'lockstep, {nodes}: {loop["steps"]} steps in {loop["wall_time"]:.2f} s = '
          f'{rate:,.0f} steps/s ({rate / 1000:.2f}x real time at 1 kHz); loop delay p50 '
          f'{loop["loop_delay_us"]["p50"]:.0f} us p99 {loop["loop_delay_us"]["p99"]:.0f} us')
    for kind, limit in limits.items():
        print(f'  = {100 * rate / limit:.0f} % of the ping-pong ({kind}) limit')
    return 0


if __name__ == '__main__':
    sys.exit(main())
