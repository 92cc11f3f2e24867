"""``panto replay`` over real DDS: a child process replays a bag into this process."""

import os
import signal
import subprocess
import sys
import threading

import pytest

from test.conftest import wait_until

_BASE = os.environ.get('PANTO_TEST_DOMAIN_BASE')
DOMAIN = str(int(_BASE) + 14) if _BASE else str(120 + os.getpid() % 80)
N = 40
T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope='module')
def ros():
    """Yield (node, received list, lock) with an executor spinning in a thread."""
    os.environ['ROS_DOMAIN_ID'] = DOMAIN
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('replay_test_subscriber', context=ctx)
    got = []
    lock = threading.Lock()
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

    def keep(topic):
        def cb(data):
            with lock:
                got.append((topic, data))
        return cb

    for topic, cls in (('/contact_force', WrenchStamped), ('/train/odometry', Odometry),
                       ('/clock', Clock)):
        node.create_subscription(cls, topic, keep(topic), qos, raw=True)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node, got, lock
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    thread.join(5)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Write a small bag: two interleaved topics at 100 Hz for 0.4 s; return (path, sent)."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from panto_ros.bag import BagWriter, qos
    folder = tmp_path_factory.mktemp('replay') / 'small'
    sent = {'/contact_force': [], '/train/odometry': []}
    with BagWriter(folder) as w:
        w.add_topic('/contact_force', 'geometry_msgs/msg/WrenchStamped', qos.profile())
        w.add_topic('/train/odometry', 'nav_msgs/msg/Odometry', qos.profile())
        for i in range(N):
            f = WrenchStamped()
            f.header.stamp.sec = i
            f.wrench.force.z = 100.0 + i
            o = Odometry()
            o.pose.pose.position.x = 0.3 * i
            for topic, msg, dt in (('/contact_force', f, 0), ('/train/odometry', o, 5)):
                cdr = bytes(serialize_message(msg))
                w.write(topic, cdr, T0 + i * 10_000_000 + dt * 1_000_000)
                sent[topic].append(cdr)
    return folder, sent


def replay(bag, *options):
    cmd = [sys.executable, '-m', 'panto_ros.cli', 'replay', str(bag),
           '--wait-for-subscribers', '1', *options]
    return subprocess.Popen(cmd, env=os.environ.copy(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def by_topic(got, lock):
    with lock:
        out = {}
        for topic, data in got:
            out.setdefault(topic, []).append(data)
        return out


def clock_ns(cdr):
    from builtin_interfaces.msg import Time  # noqa: F401 (message package present)
    sec = int.from_bytes(cdr[4:8], 'little', signed=True)
    nsec = int.from_bytes(cdr[8:12], 'little')
    return sec * 10**9 + nsec


def test_replays_every_message_in_order_with_clock(ros, bag):
    node, got, lock = ros
    path, sent = bag
    with lock:
        got.clear()
    proc = replay(path, '--rate', '2')
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert f'published {2 * N} messages' in err
    wait_until(lambda: all(len(by_topic(got, lock).get(t, [])) >= N for t in sent), 20,
               'every replayed message')
    recv = by_topic(got, lock)
    for topic, msgs in sent.items():
        assert recv[topic] == msgs  # same bytes, same order, nothing extra
    clocks = [clock_ns(c) for c in recv['/clock']]
    assert clocks == sorted(clocks)
    assert clocks[0] >= T0 and clocks[-1] == T0 + (N - 1) * 10_000_000 + 5_000_000


def test_topics_filter_and_no_clock(ros, bag):
    node, got, lock = ros
    path, sent = bag
    with lock:
        got.clear()
    proc = replay(path, '--rate', '4', '--topics', '/contact_force', '--no-clock')
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    wait_until(lambda: len(by_topic(got, lock).get('/contact_force', [])) >= N, 20, 'messages')
    recv = by_topic(got, lock)
    assert recv == {'/contact_force': sent['/contact_force']}


def test_loop_until_ctrl_c(ros, bag):
    node, got, lock = ros
    path, sent = bag
    with lock:
        got.clear()
    proc = replay(path, '--rate', '4', '--loop')
    try:
        wait_until(lambda: len(by_topic(got, lock).get('/contact_force', [])) > 2 * N, 20,
                   'a third pass of the loop')
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 130, err
    assert 'Traceback' not in err and 'interrupted after' in err
    recv = by_topic(got, lock)['/contact_force']
    first = sent['/contact_force']
    assert recv[:2 * N] == first + first  # each pass replays the bag in order


def test_unknown_topic_lists_the_bag(bag, capsys):
    from panto_ros.cli import main
    path, _ = bag
    assert main(['replay', str(path), '--topics', '/nope']) == 2
    err = capsys.readouterr().err
    assert "no topic '/nope'" in err and '/contact_force (geometry_msgs/msg/WrenchStamped' in err


@pytest.fixture(scope='module')
def lockstep_bag(tmp_path_factory):
    """Write a bag with a recorded /clock (simulation time from 0) and /contact_force."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from panto_ros.bag import BagWriter
    folder = tmp_path_factory.mktemp('replay') / 'lockstep'
    clocks, forces = [], []
    with BagWriter(folder) as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        w.add_topic('/contact_force', 'geometry_msgs/msg/WrenchStamped')
        for i in range(N):
            c = Clock()
            c.clock.nanosec = i * 1_000_000  # 1 ms steps of simulation time
            f = WrenchStamped()
            f.header.stamp = c.clock
            for topic, msg, store in (('/clock', c, clocks), ('/contact_force', f, forces)):
                cdr = bytes(serialize_message(msg))
                w.write(topic, cdr, T0 + i * 5_000_000)
                store.append(cdr)
    return folder, clocks, forces


def test_recorded_clock_is_replayed_by_default(ros, lockstep_bag):
    node, got, lock = ros
    path, clocks, forces = lockstep_bag
    with lock:
        got.clear()
    proc = replay(path, '--rate', '4', '--topics', '/contact_force')
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    wait_until(lambda: len(by_topic(got, lock).get('/clock', [])) >= N, 20, 'the recorded clock')
    recv = by_topic(got, lock)
    assert recv['/clock'] == clocks and recv['/contact_force'] == forces
    assert clock_ns(recv['/clock'][-1]) == (N - 1) * 1_000_000  # simulation time


def test_clock_flag_replaces_recorded_clock_with_bag_time(ros, lockstep_bag):
    node, got, lock = ros
    path, clocks, forces = lockstep_bag
    with lock:
        got.clear()
    proc = replay(path, '--rate', '4', '--clock')
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    wait_until(lambda: len(by_topic(got, lock).get('/contact_force', [])) >= N, 20, 'messages')
    wait_until(lambda: clock_ns(by_topic(got, lock)['/clock'][-1]) == T0 + (N - 1) * 5_000_000,
               20, 'the bag time of the last message on /clock')
    values = [clock_ns(c) for c in by_topic(got, lock)['/clock']]
    assert all(v >= T0 for v in values)  # bag time only: no recorded simulation time


@pytest.fixture(scope='module')
def damaged_bag(tmp_path_factory):
    """Write small chunks and flip a byte of one; return (path, kept, lost, offset)."""
    from geometry_msgs.msg import WrenchStamped
    from mcap.reader import SeekingReader
    from rclpy.serialization import serialize_message

    from panto_ros.bag import BagWriter
    folder = tmp_path_factory.mktemp('replay') / 'damaged'
    sent = []
    with BagWriter(folder, chunk_size=600) as w:
        w.add_topic('/contact_force', 'geometry_msgs/msg/WrenchStamped')
        for i in range(N):
            f = WrenchStamped()
            f.wrench.force.z = 100.0 + i
            cdr = bytes(serialize_message(f))
            w.write('/contact_force', cdr, T0 + i * 5_000_000)
            sent.append((T0 + i * 5_000_000, cdr))
    path = folder / 'damaged_0.mcap'
    with open(path, 'rb') as fh:
        chunks = SeekingReader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 3
    bad = chunks[1]
    data = bytearray(path.read_bytes())
    data[bad.chunk_start_offset + bad.chunk_length - 10] ^= 0xFF
    path.write_bytes(bytes(data))
    lost = [c for t, c in sent if bad.message_start_time <= t <= bad.message_end_time]
    kept = [c for t, c in sent if not bad.message_start_time <= t <= bad.message_end_time]
    assert lost and kept
    return folder, kept, lost, bad.chunk_start_offset


def test_damaged_chunk_is_skipped_with_a_warning(ros, damaged_bag):
    node, got, lock = ros
    path, kept, lost, offset = damaged_bag
    with lock:
        got.clear()
    proc = replay(path, '--rate', '4', '--no-clock')
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert 'Traceback' not in err
    assert f'chunk 1 at byte {offset} is damaged' in err
    assert f'{len(lost)} messages lost' in err
    assert f'published {len(kept)} messages' in err
    wait_until(lambda: len(by_topic(got, lock).get('/contact_force', [])) >= len(kept), 20,
               'the intact messages')
    assert by_topic(got, lock)['/contact_force'] == kept  # intact chunks, unchanged


def test_strict_refuses_a_damaged_bag(damaged_bag, capsys):
    from panto_ros.cli import main
    path, kept, lost, offset = damaged_bag
    assert main(['replay', str(path), '--strict']) == 3
    err = capsys.readouterr().err
    assert 'is damaged' in err and f'{len(lost)} messages lost' in err
    assert 'Traceback' not in err
