"""The quality monitor's polled batches: decoded as rclpy decodes them, bad samples counted.

In-process, on the test's domain: the monitor's own raw subscriptions are handed
payloads as a poll takes them (the end-to-end runs in test_lockstep and test_faults
check that every sample of a run is taken and that the report equals panto analyze's).
"""

import pytest
import rclpy

from panto_ros.nodes.quality_monitor import QualityMonitor


@pytest.fixture
def monitor(domain):
    rclpy.init(domain_id=domain)
    node = QualityMonitor()
    yield node
    node.destroy_node()
    rclpy.shutdown()


def _force(k):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    m = WrenchStamped()
    m.header.stamp.nanosec = k * 1_000_000
    m.header.frame_id = 'panhead'
    m.wrench.force.z = 100.0 + k
    return serialize_message(m)


def _odometry(k):
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    m = Odometry()
    m.header.stamp.nanosec = k * 1_000_000
    m.header.frame_id, m.child_frame_id = 'track', 'train'
    m.pose.pose.position.x = 0.0833 * k
    m.twist.twist.linear.x = 83.3
    return serialize_message(m)


def test_a_polled_batch_is_paired_and_counted(monitor):
    (sub_f, on_f, *_), (sub_o, on_o, *_) = monitor._polled
    on_f(sub_f, [_force(k) for k in range(5)])           # t0 and four steps
    on_o(sub_o, [_odometry(k) for k in range(1, 5)])     # odometry from t1 on
    assert monitor.force_count == 5 and monitor.odometry_count == 4
    assert monitor.last_force == 4_000_000 and monitor.speed == pytest.approx(83.3)
    assert monitor.last_stamp == 4_000_000 and monitor.unpaired == 0
    assert len(monitor.queue) == 4  # paired, waiting for the line geometry
    assert [f for _, f, _ in monitor.queue] == [101.0, 102.0, 103.0, 104.0]
    assert [x for _, _, x in monitor.queue] == pytest.approx([0.0833 * k for k in range(1, 5)])
    on_f(sub_f, [_force(4)])                             # a re-send: ignored
    assert monitor.repeats == 1 and monitor.force_count == 5


def test_a_sample_that_does_not_decode_is_counted_and_degrades(monitor):
    (sub_f, on_f, *_), _ = monitor._polled
    on_f(sub_f, [_force(0), b'\x00\x01\x00\x00\x01', _force(1)])
    # The batch went one by one: the two good samples count, the bad one is named.
    assert monitor.force_count == 2 and monitor.undecodable == 1
    reasons, _ = monitor.degradation()
    assert '1 contact_force/train/odometry samples did not decode' in reasons
    assert monitor.report()['undecodable_samples'] == 1
