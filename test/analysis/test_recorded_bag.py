"""A bag written by the project's recorder node over real DDS, analysed by panto analyze."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from test.conftest import wait_until

N = 1500


def _counts(bag):
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    except (OSError, yaml.YAMLError):
        return {}
    if not info:
        return {}
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['rosbag2_bagfile_information']['topics_with_message_count']}


def test_recorder_bag_round_trip(tmp_path, capsys):
    pytest.importorskip('rclpy')
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from panto_ros import cli
    from panto_ros.analysis.analyze import geometry_from_catenary
    from panto_ros.bag import cdr
    from panto_ros.config import load_catenary, load_pantograph
    from panto_ros.physics import quality
    from panto_ros.physics.simulation import simulate

    line = load_catenary('monorail_rail')
    res = simulate(load_pantograph('monorail'), line, speed=60 / 3.6, distance=N * 60 / 3600)
    stamp = np.round(res.time * 1e9).astype(np.int64)
    forces = cdr.wrench_stamped(stamp, res.force)
    odo = cdr.odometry(stamp, res.position, np.full(N, res.speed))

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('analyze_test_publisher', context=ctx)
    bag = tmp_path / 'recorded'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'panto_ros.nodes.recorder', '--ros-args', '-p', f'bag:={bag}',
         '-p', 'discovery_period_s:=0.1', '-p', 'flush_period_s:=0.2',
         '-p', "exclude:=['/rosout', '/parameter_events']"],
        env=os.environ.copy(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        geo = node.create_publisher(String, '/line/geometry', latched)
        geo.publish(cdr.string(json.dumps(geometry_from_catenary(line))))
        stream = QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE)
        pf = node.create_publisher(WrenchStamped, '/contact_force', stream)
        po = node.create_publisher(Odometry, '/train/odometry', stream)
        for pub in (geo, pf, po):
            wait_until(lambda pub=pub: pub.get_subscription_count() >= 1, 30,
                       f'the recorder on {pub.topic_name}', proc=proc)
        for i in range(N):
            pf.publish(forces[i].tobytes())
            po.publish(odo[i].tobytes())
        wait_until(lambda: _counts(bag).get('/contact_force') == N
                   and _counts(bag).get('/train/odometry') == N, 30,
                   'every message in the bag', proc=proc)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert proc.returncode == 0, out
    rc = cli.main(['analyze', str(bag), '--json', '--no-progress', '--window', 'none'])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert doc['topics'] == {'force': '/contact_force', 'odometry': '/train/odometry',
                             'panhead': None, 'geometry': 'bag'}
    want = quality.compute(res.force, res.position, time=res.time, filter_hz=20.0,
                           fs=1000.0)
    q = doc['quality']
    for key in ('fm', 's', 'min', 'max', 'offline_rate', 'distance', 'duration'):
        assert q[key] == pytest.approx(getattr(want, key), rel=1e-9, abs=1e-9), key
    assert q['samples'] == N
