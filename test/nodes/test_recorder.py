"""The recorder node over real DDS: a child process records what this process publishes."""

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from ..conftest import wait_until

_BASE = os.environ.get('PANTO_TEST_DOMAIN_BASE')
# Outside the domain fixture's 20-99 and test_replay's 120-199.
DOMAIN = str(int(_BASE) + 15) if _BASE else str(100 + os.getpid() % 20)
N = 200


@pytest.fixture(scope='module')
def ros():
    """Yield a node in its own rclpy context on a per-run domain, localhost only."""
    os.environ['ROS_DOMAIN_ID'] = DOMAIN
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('recorder_test_publisher', context=ctx)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def start_recorder(bag, *params):
    args = [sys.executable, '-m', 'panto_ros.nodes.recorder', '--ros-args',
            '-p', f'bag:={bag}', '-p', 'discovery_period_s:=0.1', '-p', 'flush_period_s:=0.2',
            '-p', "exclude:=['/rosout', '/parameter_events', '/diagnostics']"]  # its own
    for p in params:
        args += ['-p', p]
    # The parent's full environment: the ROS wheels' LD_LIBRARY_PATH bootstrap needs it.
    return subprocess.Popen(args, env=os.environ.copy(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def recorded_counts(bag):
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['rosbag2_bagfile_information']['topics_with_message_count']}


def samples():
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    forces, states = [], []
    for i in range(N):
        w = WrenchStamped()
        w.header.stamp.sec = i
        w.header.frame_id = 'panhead'
        w.wrench.force.z = 120.0 + i
        forces.append(bytes(serialize_message(w)))
        j = JointState()
        j.header.stamp.sec = i
        j.name = ['panhead', 'frame']
        j.position = [0.001 * i, 0.002 * i]
        states.append(bytes(serialize_message(j)))
    return forces, states


def publish_and_wait(node, proc, bag, topics):
    """Create publishers, wait for the recorder to match, publish, wait for the bag."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    pubs = []
    for topic, cls, durability, payloads in topics:
        qos = QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE,
                         durability=durability or DurabilityPolicy.VOLATILE)
        pubs.append((node.create_publisher(cls, topic, qos), payloads))
    for pub, _ in pubs:
        wait_until(lambda pub=pub: pub.get_subscription_count() >= 1, 20,
                   f'the recorder to subscribe to {pub.topic_name}', proc=proc)
    for pub, payloads in pubs:
        for cdr in payloads:
            pub.publish(cdr)  # raw CDR bytes: published as they are
    return pubs


def check_with_rosbags_and_mcap(bag, expect):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        assert {c.topic: c.msgcount for c in r.connections} == {
            t: len(p) for t, p in expect.items()}
        got = {}
        for conn, _, raw in r.messages():
            got.setdefault(conn.topic, []).append(raw)
        assert got == expect
    (mcap,) = bag.glob('*.mcap')
    with open(mcap, 'rb') as f:
        summary = make_reader(f).get_summary()
        assert summary.statistics.message_count == sum(len(p) for p in expect.values())


def test_records_two_topics_and_stops_on_sigint(ros, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import DurabilityPolicy
    from sensor_msgs.msg import JointState

    from panto_ros.bag import BagReader
    bag = tmp_path / 'rec'
    forces, states = samples()
    proc = start_recorder(bag)
    try:
        publish_and_wait(ros, proc, bag, [
            ('/contact_force', WrenchStamped, None, forces),
            ('/panhead/state', JointState, DurabilityPolicy.TRANSIENT_LOCAL, states)])
        wait_until(lambda: recorded_counts(bag).get('/contact_force') == N
                   and recorded_counts(bag).get('/panhead/state') == N, 20,
                   'all messages in the bag', proc=proc)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert '400 messages' in out and '/contact_force: 200' in out
    expect = {'/contact_force': forces, '/panhead/state': states}
    with BagReader(bag) as r:
        assert not r.recovered
        assert r.topics() == {'/contact_force': ('geometry_msgs/msg/WrenchStamped', N),
                              '/panhead/state': ('sensor_msgs/msg/JointState', N)}
        got = {}
        for topic, _, log, pub, data in r.messages_with_publish_time():
            got.setdefault(topic, []).append(data)
            assert 0 < pub <= log + 1_000_000  # sender stamp, then receive time
        assert got == expect  # the exact bytes, in order
        assert r.offered_qos('/contact_force')[0]['reliability'] == 'reliable'
        assert r.offered_qos('/panhead/state')[0]['durability'] == 'transient_local'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 2 * N
    check_with_rosbags_and_mcap(bag, expect)


def test_sigterm_closes_bag_and_topics_filter(ros, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from panto_ros.bag import BagReader
    bag = tmp_path / 'term'
    forces, states = samples()
    proc = start_recorder(bag, "topics:=['/term/force']")
    try:
        publish_and_wait(ros, proc, bag, [('/term/force', WrenchStamped, None, forces)])
        ros.create_publisher(JointState, '/term/state', 10).publish(states[0])
        wait_until(lambda: recorded_counts(bag).get('/term/force') == N, 20,
                   'all messages in the bag', proc=proc)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    with BagReader(bag) as r:
        assert not r.recovered  # closed with summary and footer
        assert r.topics() == {'/term/force': ('geometry_msgs/msg/WrenchStamped', N)}
        assert [m[3] for m in r.messages()] == forces
    check_with_rosbags_and_mcap(bag, {'/term/force': forces})


def test_refuses_to_overwrite_existing_bag(ros, tmp_path):
    from panto_ros.bag import BagWriter
    bag = tmp_path / 'old'
    with BagWriter(bag) as w:
        w.add_topic('/x', 'std_msgs/msg/String')
    before = (bag / 'old_0.mcap').read_bytes()
    proc = start_recorder(bag)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert 'already exists' in out and 'overwrite' in out
    assert (bag / 'old_0.mcap').read_bytes() == before


def test_records_latched_message_published_before_it_started(ros, tmp_path):
    # The line geometry is published once, transient-local, before the recorder runs:
    # the recorder must request transient-local (all publishers offer it) to get it.
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from panto_ros.bag import BagReader
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = ros.create_publisher(String, '/line/geometry', latched)
    cdr = bytes(serialize_message(String(data='{"spans": 10}')))
    pub.publish(cdr)
    bag = tmp_path / 'latched'
    proc = start_recorder(bag, "topics:=['/line/geometry']")
    try:
        wait_until(lambda: recorded_counts(bag).get('/line/geometry') == 1, 20,
                   'the latched message in the bag', proc=proc)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    with BagReader(bag) as r:
        (got,) = [m[3] for m in r.messages()]
        # DDS carries payloads padded to a multiple of 4 bytes (22 -> 24 here): the bag
        # holds what arrived, which CDR readers accept (rosbags allows up to 3 bytes).
        assert got[:len(cdr)] == cdr and len(got) == -(-len(cdr) // 4) * 4
        assert r.offered_qos('/line/geometry')[0]['durability'] == 'transient_local'
    ros.destroy_publisher(pub)


def test_use_sim_time_logs_the_simulation_clock(ros, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from panto_ros.bag import BagReader
    bag = tmp_path / 'sim'
    forces, _ = samples()
    qos = QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE)
    clock_pub = ros.create_publisher(Clock, '/clock', 10)
    pub = ros.create_publisher(WrenchStamped, '/sim/force', qos)
    proc = start_recorder(bag, 'use_sim_time:=true', "topics:=['/sim/force']")
    sim = Clock()
    sim.clock.sec = 5
    try:
        # The recorder subscribes only once its clock runs: keep the clock ticking.
        def clock_and_match():
            clock_pub.publish(sim)
            return pub.get_subscription_count() >= 1
        wait_until(clock_and_match, 20, 'the recorder to subscribe after /clock started',
                   proc=proc)
        for cdr in forces[:20]:
            pub.publish(cdr)
        wait_until(lambda: recorded_counts(bag).get('/sim/force') == 20, 20, 'messages', proc=proc)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    with BagReader(bag) as r:
        logs = [m[2] for m in r.messages()]
    assert logs == [5_000_000_000] * 20  # simulation time, not the wall clock
    ros.destroy_publisher(pub)
    ros.destroy_publisher(clock_pub)


def test_sigint_under_load_leaves_a_consistent_bag(ros, tmp_path):
    # Stopped while messages keep arriving: the bag must still be closed (summary and
    # footer), with the summary's counts matching the messages actually stored.
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from panto_ros.bag import BagReader
    bag = tmp_path / 'busy'
    forces, _ = samples()
    pub = ros.create_publisher(WrenchStamped, '/busy/force',
                               QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    proc = start_recorder(bag, "topics:=['/busy/force']")
    stopped = False
    try:
        wait_until(lambda: pub.get_subscription_count() >= 1, 20, 'the recorder', proc=proc)
        deadline = time.monotonic() + 20
        while recorded_counts(bag).get('/busy/force', 0) < 2000:
            assert time.monotonic() < deadline, 'recorder too slow'
            for cdr in forces:
                pub.publish(cdr)
            time.sleep(0.005)
        proc.send_signal(signal.SIGINT)
        stopped = True
        for _ in range(20):  # keep publishing while it closes
            for cdr in forces:
                pub.publish(cdr)
        proc.send_signal(signal.SIGINT)  # a second Ctrl-C while closing is harmless
    finally:
        if not stopped:
            proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    with BagReader(bag) as r:
        assert not r.recovered
        stored = [m[3] for m in r.messages()]
        assert r.topics()['/busy/force'][1] == len(stored) >= 2000
    check_with_rosbags_and_mcap(bag, {'/busy/force': stored})
    ros.destroy_publisher(pub)


def test_a_recorder_that_takes_too_slowly_names_its_loss(ros, tmp_path):
    # A history of 10 taken every 0.5 s against bursts of 400: the samples are
    # overwritten in the reader. The counts reach /diagnostics (WARN naming the topic and
    # the cause) and metadata.yaml, and every sample sent is accounted for.
    import json

    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    from panto_ros.nodes.common import DIAGNOSTICS_QOS, WARN
    bag = tmp_path / 'slow'
    pub = ros.create_publisher(WrenchStamped, '/slow/force', qos_profile_sensor_data)
    seen = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name == 'recorder: recording':
                seen.update(level=st.level, message=st.message,
                            values={kv.key: kv.value for kv in st.values})
    sub = ros.create_subscription(DiagnosticArray, '/diagnostics', on_diag, DIAGNOSTICS_QOS)
    executor = SingleThreadedExecutor(context=ros.context)
    executor.add_node(ros)
    msg = WrenchStamped()
    sent = 0

    def send(n: int) -> None:
        nonlocal sent
        for _ in range(n):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(sent * 1_000_000,
                                                                    1_000_000_000)
            pub.publish(msg)
            sent += 1

    def taken() -> int:
        executor.spin_once(timeout_sec=0.02)
        return int(seen.get('values', {}).get('slow/force.taken', 0))

    proc = start_recorder(bag, "topics:=['/slow/force']", 'queue_depth:=10',
                          'poll_period_s:=0.5', 'diagnostics_period_s:=0.1')
    try:
        # One sample at a time until the recorder takes one: its reader has matched ours.
        wait_until(lambda: send(1) or taken() >= 1, 30, lambda: f'a first take: {seen}',
                   proc=proc)
        first = taken()
        for _ in range(3):
            send(400)
            wait_until(lambda target=first + 1: taken() >= target, 10,
                       lambda: f'the burst taken: {seen}', proc=proc)
            first = taken()
        send(1)  # a last one taken after the last burst's gap
        wait_until(lambda: int(seen['values'].get('slow/force.overwritten', 0)) >= 3 * 380
                   and taken() + int(seen['values']['slow/force.missed'])
                   + int(seen['values']['slow/force.before_start']) == sent, 10,
                   lambda: f'the counts of {sent} samples in /diagnostics: {seen}', proc=proc)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        executor.remove_node(ros)
        ros.destroy_subscription(sub)
        ros.destroy_publisher(pub)
    assert proc.returncode == 0, out
    v = seen['values']
    assert seen['level'] == WARN, seen
    assert seen['message'].startswith('readers missed samples: /slow/force: '
                                      f'{v["slow/force.missed"]} overwritten in its reader '
                                      '(keep-last depth 10, backlog up to '), seen
    assert v['slow/force.depth'] == '10' and int(v['slow/force.max_backlog']) >= 10, v
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    losses = json.loads(info['custom_data']['reader_losses'])['/slow/force']
    assert losses['taken'] + losses['missed'] + losses['before_start'] == sent, losses
    assert losses['missed'] == losses['overwritten'] + losses['lost'], losses
    assert losses['overwritten'] >= 3 * 380, losses  # at most 2 x 10 of each burst kept
    assert losses['taken'] == recorded_counts(bag)['/slow/force'], losses
