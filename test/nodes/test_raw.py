"""The loop's serialized-message fast path (nodes.raw) against rclpy's own serialization.

Messages are compared after deserializing: Fast CDR leaves alignment padding undefined.
"""

import math
import struct

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from panto_ros.nodes import raw
from panto_ros.nodes.raw import (
    NotPlainCDR,
    Template,
    Writer,
    decode_or_deserialize,
    header_stamp,
    joint_entry,
    wrench_force,
)

# Every alignment case of the string that precedes the numbers.
FRAME_IDS = ['', 'a', 'ab', 'abc', 'abcd', 'abcde', 'panhead', 'abcdefgh']


def _put_force(msg, v):
    msg.wrench.force.z = v[0]


def _state(frame_id, names):
    msg = JointState()
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = [0.0] * len(names)
    msg.velocity = [0.0] * len(names)
    msg.effort = [0.0] * len(names)
    return msg


def _put_state(msg, v):
    n = len(msg.position)
    for k in range(n):
        msg.position[k], msg.velocity[k], msg.effort[k] = v[k], v[n + k], v[2 * n + k]


@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_wrench_template_and_decoder_equal_rclpy(frame_id):
    msg = WrenchStamped()
    msg.header.frame_id = frame_id
    t = Template(msg, header_stamp, _put_force, 1)
    data = t.fill(3_000_000_007, -117.625)
    ref = WrenchStamped()
    ref.header.frame_id = frame_id
    ref.header.stamp = Time(sec=3, nanosec=7)
    ref.wrench.force.z = -117.625
    assert deserialize_message(data, WrenchStamped) == ref
    assert wrench_force(data) == (3_000_000_007, -117.625)
    # The next step's fill overwrites every field it owns.
    assert wrench_force(t.fill(12, 1.0)) == (12, 1.0)


@pytest.mark.parametrize('frame_id', FRAME_IDS)
@pytest.mark.parametrize('names', [['contact_wire'], ['head', 'frame', 'contact_wire'],
                                   ['contact_wire', 'x'], ['a', 'bb', 'ccc', 'dddd']])
def test_joint_state_template_and_decoder_equal_rclpy(frame_id, names):
    n = len(names)
    values = [0.5 + k for k in range(3 * n)]
    t = Template(_state(frame_id, names), header_stamp, _put_state, 3 * n)
    data = t.fill(7_123_456_789, *values)
    ref = _state(frame_id, names)
    ref.header.stamp = Time(sec=7, nanosec=123_456_789)
    _put_state(ref, values)
    assert deserialize_message(data, JointState) == ref
    if 'contact_wire' in names:
        i = names.index('contact_wire')
        assert joint_entry(data, 'contact_wire') == (7_123_456_789, values[i], values[n + i])
    else:
        assert joint_entry(data, 'contact_wire') is None


def test_joint_entry_without_position_or_velocity_is_none():
    msg = _state('', ['contact_wire'])
    msg.velocity = []
    assert joint_entry(serialize_message(msg), 'contact_wire') is None
    msg = _state('', ['x', 'contact_wire'])
    msg.position = [1.0]  # shorter than the names: no position for the second joint
    assert joint_entry(serialize_message(msg), 'contact_wire') is None


def test_odometry_and_clock_templates_equal_rclpy():
    odom = Odometry()
    odom.header.frame_id = 'track'
    odom.child_frame_id = 'contact_point'
    odom.pose.pose.orientation.w = 1.0

    def put(m, v):
        m.pose.pose.position.x, m.twist.twist.linear.x = v
    data = Template(odom, header_stamp, put, 2).fill(2_500_000_000, 1234.5, 83.25)
    got = deserialize_message(data, Odometry)
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (2, 500_000_000)
    assert (got.pose.pose.position.x, got.twist.twist.linear.x) == (1234.5, 83.25)
    assert got.child_frame_id == 'contact_point' and got.pose.pose.orientation.w == 1.0
    data = Template(Clock(), lambda m: m.clock, lambda m, v: None, 0).fill(4_000_000_001)
    assert deserialize_message(data, Clock) == Clock(clock=Time(sec=4, nanosec=1))


def test_a_field_the_put_does_not_write_is_refused():
    # A put that misses its field leaves no marker to find: no template, not a bad one.
    with pytest.raises(NotPlainCDR, match='field 0 not found'):
        Template(WrenchStamped(), header_stamp, lambda m, v: None, 1)


def _big_endian_wrench(sec, nsec, frame_id, fz):
    body = struct.pack('>iI', sec, nsec)
    s = frame_id.encode() + b'\x00'
    body += struct.pack('>I', len(s)) + s
    body += b'\x00' * (-len(body) % 8)
    body += struct.pack('>6d', 0.0, 0.0, fz, 0.0, 0.0, 0.0)
    return b'\x00\x00\x00\x00' + body


def test_other_encodings_fall_back_to_rclpy_and_garbage_is_none():
    data = _big_endian_wrench(5, 6, 'panhead', 99.5)
    with pytest.raises(NotPlainCDR, match='encapsulation'):
        wrench_force(data)
    got = decode_or_deserialize(data, WrenchStamped, wrench_force,
                                lambda m: (m.header.stamp.sec, m.wrench.force.z))
    assert got == (5, 99.5)
    assert decode_or_deserialize(b'\x00\x01\x00\x00\xff', WrenchStamped, wrench_force,
                                 lambda m: 1) is None
    assert decode_or_deserialize(b'\x07\x07', JointState,
                                 lambda d: joint_entry(d, 'contact_wire'), lambda m: 1) is None


class _Pub:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg if isinstance(msg, bytes) else serialize_message(msg))


def test_writer_without_a_template_publishes_the_message(monkeypatch):
    msg = WrenchStamped()
    msg.header.frame_id = 'panhead'
    fast, slow = _Pub(), _Pub()
    Writer(fast, msg, header_stamp, _put_force, 1).publish(1_000_000_002, 3.5)

    def refuse(*a, **k):
        raise NotPlainCDR('test')
    monkeypatch.setattr(raw, 'Template', refuse)
    w = Writer(slow, msg, header_stamp, _put_force, 1)
    assert w.template is None
    w.publish(1_000_000_002, 3.5)
    assert wrench_force(fast.sent[0]) == wrench_force(slow.sent[0]) == (1_000_000_002, 3.5)


def test_nan_force_survives_the_bytes():
    t = Template(WrenchStamped(), header_stamp, _put_force, 1)
    assert math.isnan(wrench_force(t.fill(1, math.nan))[1])


def test_the_nodes_streams_get_templates():
    # The messages and puts of catenary and pantograph_sim (a template they could not
    # build would silently fall back to the slow path). Odometry's padding before its
    # pose is where byte comparison failed: rclpy leaves it undefined.
    from panto_ros.nodes import catenary, pantograph_sim
    odom = Odometry()
    odom.header.frame_id = 'track'
    odom.child_frame_id = 'contact_point'
    odom.pose.pose.orientation.w = 1.0
    wire = JointState(name=['contact_wire'], position=[0.0], velocity=[0.0], effort=[0.0])
    state = _state('panhead', ['a', 'b', 'c'])
    for msg, stamp, put, n in (
            (odom, header_stamp, catenary._put_odometry, 2),
            (wire, header_stamp, catenary._put_wire, 3),
            (WrenchStamped(), header_stamp, pantograph_sim._put_force, 1),
            (state, header_stamp, pantograph_sim._put_state, 9),
            (Clock(), pantograph_sim._clock_stamp, pantograph_sim._put_nothing, 0)):
        assert Writer(_Pub(), msg, stamp, put, n).template is not None, type(msg).__name__


def test_catenary_refuses_an_unreadable_force_and_reads_another_encoding(domain, tmp_path):
    # End to end over DDS: a malformed sample is counted and refused, the node keeps
    # running; a big-endian t0 sample (not what the fast decoder reads) is deserialized
    # by rclpy and answered with the t0 wire.
    import json
    import os
    import signal
    import subprocess
    import sys
    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from panto_ros.nodes.common import LOCKSTEP_QOS

    from .conftest import ROOT, wait_until
    report = tmp_path / 'catenary.json'
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT),
                                                       os.environ.get('PYTHONPATH', '')]))
    cat = subprocess.Popen([sys.executable, '-m', 'panto_ros.nodes.catenary', '--ros-args',
                            '-p', 'mode:=lockstep', '-p', f'report_path:={report}'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('raw_probe', context=ctx)
    wires = []
    sub = node.create_subscription(JointState, 'wire/excitation', wires.append, LOCKSTEP_QOS,
                                   raw=True)
    pub = node.create_publisher(WrenchStamped, 'contact_force', LOCKSTEP_QOS)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    spin = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05)
                                            for _ in iter(stop.is_set, True)], daemon=True)
    spin.start()
    try:
        wait_until(lambda: pub.get_subscription_count() >= 1
                   and sub.get_publisher_count() >= 1, 60, 'the catenary matched', proc=cat)
        pub.publish(b'\x00\x01\x00\x00\x01\x02')
        pub.publish(_big_endian_wrench(0, 0, 'panhead', 100.0))
        wait_until(lambda: wires, 30, 'the t0 wire state', proc=cat)
        t, z, v = joint_entry(wires[0], 'contact_wire')
        assert t == 0 and math.isfinite(z) and v == 0.0
    finally:
        stop.set()
        spin.join(timeout=2)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        cat.send_signal(signal.SIGINT)
        out, _ = cat.communicate(timeout=30)
    assert cat.returncode == 0, out
    rep = json.loads(report.read_text())
    # (DDS pads the 6 bytes to a multiple of 4.)
    assert 'unreadable contact_force sample (8 bytes, not a WrenchStamped in CDR)' in out
    assert rep['refused_unreadable'] == 1 and rep['refused_nonfinite'] == 0, rep
