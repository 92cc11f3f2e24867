"""Sustained recording rate of the recorder node, with none lost, and its CPU time.

Starts ``panto_ros.nodes.recorder`` as a process (as panto run does), publishes raw
WrenchStamped CDR at a paced target rate on reliable QoS from this process, waits until
the recorder has written every message (metadata.yaml counts), stops it with SIGINT and
reads the bag. Prints, per target rate: achieved publish rate, recorded, lost, and the
recorder's CPU seconds (user + system) during the run, per second and per message, and
for its whole life. Not a test.

    PYTHONPATH=. /work/venv/bin/python bench/bench_recorder.py [--rates 5000 20000]
        [--seconds 5]

The recorder runs on the common executor policy (panto_ros.nodes.common.make_executor:
the wait-set executor, which its raw subscriptions need).
"""

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

import yaml


def cpu_seconds(pid):
    """Return user + system CPU seconds of a live process (from /proc)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rates', type=float, nargs='+', default=[5000, 10000, 20000, 30000])
    ap.add_argument('--seconds', type=float, default=5.0)
    args = ap.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message

    from panto_ros.bag import BagReader

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(WrenchStamped, '/bench/force', qos)
    m = WrenchStamped()
    m.header.frame_id = 'panhead'
    cdr = bytes(serialize_message(m))
    print(f'payload={len(cdr)} B  cores={os.cpu_count()}')
    print(f'{"target/s":>9} {"sent/s":>9} {"sent":>8} {"recorded":>9} {"lost":>6} '
          f'{"cpu s":>7} {"cpu/s":>6} {"us/msg":>7} {"cpu all":>8}')
    print('(cpu s: recorder CPU while publishing and draining; cpu all: whole process '
          'life including start-up and closing)')
    with tempfile.TemporaryDirectory() as tmp:
        for k, rate in enumerate(args.rates):
            bag = os.path.join(tmp, f'bench{k}')
            proc = subprocess.Popen(
                [sys.executable, '-m', 'panto_ros.nodes.recorder', '--ros-args',
                 '-p', f'bag:={bag}', '-p', "topics:=['/bench/force']",
                 '-p', 'discovery_period_s:=0.1',
                 '--log-level', 'warn'], env=os.environ.copy())
            deadline = time.monotonic() + 20
            while pub.get_subscription_count() < 1:
                if time.monotonic() > deadline or proc.poll() is not None:
                    sys.exit('recorder did not subscribe')
                time.sleep(0.02)
            sent = 0
            cpu0 = cpu_seconds(proc.pid)
            t0 = time.monotonic()
            batch = max(1, int(rate / 200))
            while (now := time.monotonic()) - t0 < args.seconds:
                due = int((now - t0) * rate)
                while sent < due:
                    for _ in range(min(batch, due - sent)):
                        pub.publish(cdr)
                        sent += 1
                time.sleep(0.002)
            elapsed = time.monotonic() - t0
            meta = os.path.join(bag, 'metadata.yaml')
            last, stall = -1, time.monotonic()
            while time.monotonic() - stall < 3.0:
                info = yaml.safe_load(open(meta))['rosbag2_bagfile_information']
                count = info['message_count']
                if count >= sent:
                    break
                if count != last:
                    last, stall = count, time.monotonic()
                time.sleep(0.1)
            cpu_run = cpu_seconds(proc.pid) - cpu0
            proc.send_signal(signal.SIGINT)
            _, status, usage = os.wait4(proc.pid, 0)
            with BagReader(bag) as r:
                recorded = r.topics().get('/bench/force', ('', 0))[1]
            cpu_total = usage.ru_utime + usage.ru_stime
            print(f'{rate:9.0f} {sent / elapsed:9.0f} {sent:8d} {recorded:9d} '
                  f'{sent - recorded:6d} {cpu_run:7.2f} {cpu_run / elapsed:6.2f} '
                  f'{1e6 * cpu_run / max(recorded, 1):7.1f} {cpu_total:8.2f}')
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
