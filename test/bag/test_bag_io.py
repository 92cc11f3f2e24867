"""Round trip, interoperability (mcap, mcap_ros2, rosbags) and metadata of our bags."""

import struct

from bag_samples import joint_state_cdr, odometry_cdr, wrench_cdr
import numpy as np
import pytest
import yaml

from panto_ros.bag import BagReader, BagWriter, qos

N = 300
RELIABLE = qos.profile(depth=10)
LATCHED = qos.profile(history='keep_last', depth=1, durability='transient_local')


@pytest.fixture()
def bag(tmp_path, rosbags_store):
    """Write a bag with three hot types; return (folder, {topic: [(log, pub, cdr)]})."""
    folder = tmp_path / 'run1'
    sent = {'/contact_force': [], '/train/odometry': [], '/panhead/state': []}
    with BagWriter(folder, chunk_size=4096) as w:
        w.add_topic('/contact_force', 'geometry_msgs/msg/WrenchStamped', RELIABLE)
        w.add_topic('/train/odometry', 'nav_msgs/msg/Odometry', [RELIABLE, RELIABLE])
        w.add_topic('/panhead/state', 'sensor_msgs/msg/JointState', LATCHED)
        for i in range(N):
            t = 1_700_000_000_000_000_000 + i * 1_000_000
            for topic, cdr in (('/contact_force', wrench_cdr(i)),
                               ('/train/odometry', odometry_cdr(i)),
                               ('/panhead/state', joint_state_cdr(rosbags_store, i))):
                pub = t - 1000
                w.write(topic, cdr, t + len(topic), pub)
                sent[topic].append((t + len(topic), pub, cdr))
    return folder, sent


def test_round_trip_bytes_order_and_times(bag):
    folder, sent = bag
    with BagReader(folder) as r:
        assert r.topics() == {
            '/contact_force': ('geometry_msgs/msg/WrenchStamped', N),
            '/train/odometry': ('nav_msgs/msg/Odometry', N),
            '/panhead/state': ('sensor_msgs/msg/JointState', N)}
        got = {t: [] for t in sent}
        last = -1
        for topic, _typ, log, pub, data in r.messages_with_publish_time():
            assert log >= last
            last = log
            got[topic].append((log, pub, data))
        assert got == sent
        only = [m[0] for m in r.messages(['/contact_force'])]
        assert only == ['/contact_force'] * N
        assert r.offered_qos('/panhead/state') == [LATCHED]
    # The bare .mcap file opens too.
    with BagReader(folder / 'run1_0.mcap') as r:
        assert r.topics()['/train/odometry'] == ('nav_msgs/msg/Odometry', N)


def test_metadata_yaml_layout(bag):
    folder, sent = bag
    info = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run1_0.mcap']
    logs = [m[0] for msgs in sent.values() for m in msgs]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(logs)
    assert info['duration']['nanoseconds'] == max(logs) - min(logs)
    assert info['message_count'] == 3 * N
    assert info['files'] == [{'path': 'run1_0.mcap',
                              'starting_time': info['starting_time'],
                              'duration': info['duration'], 'message_count': 3 * N}]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {k: v['message_count'] for k, v in topics.items()} == {k: N for k in sent}
    meta = topics['/contact_force']['topic_metadata']
    assert meta['serialization_format'] == 'cdr'
    assert meta['offered_qos_profiles'] == [RELIABLE]
    assert meta['type_description_hash'].startswith('RIHS01_')


def _summary_opcodes(path):
    """Return the opcodes of the summary section groups (from the summary offsets)."""
    data = path.read_bytes()
    op, length, summary_start, offsets_start, _ = struct.unpack_from('<BQQQI', data,
                                                                     len(data) - 8 - 29)
    assert op == 0x02
    pos, ops = offsets_start, []
    while pos < len(data) - 8 - 29:
        op, length = struct.unpack_from('<BQ', data, pos)
        assert op == 0x0E
        ops.append(data[pos + 9])
        pos += 9 + length
    return ops


def test_opens_in_mcap_and_mcap_ros2(bag):
    from mcap.reader import NonSeekingReader, SeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
    folder, sent = bag
    path = folder / 'run1_0.mcap'
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == 3 * N
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        assert summary.attachment_indexes == []
        assert [m.name for m in summary.metadata_indexes] == ['rosbag2']
        assert all(ci.compression == 'zstd' for ci in summary.chunk_indexes)
        assert len(summary.chunk_indexes) > 3
        forces = [dec.wrench.force.z for _, ch, _, dec in reader.iter_decoded_messages(
            topics=['/contact_force'])]
        assert forces == [100.0 + i for i in range(N)]
        chan = next(c for c in summary.channels.values() if c.topic == '/contact_force')
    with open(path, 'rb') as f:
        # Chunk and summary CRCs check out, and a streaming pass sees every record.
        assert sum(1 for _ in SeekingReader(f, validate_crcs=True).iter_messages()) == 3 * N
        f.seek(0)
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) == 3 * N
    assert yaml.safe_load(chan.metadata['offered_qos_profiles']) == [RELIABLE]
    # No empty index groups: no attachment index group at all (0x0A), metadata index
    # group (0x0D) present because it is not empty.
    ops = _summary_opcodes(path)
    assert 0x0A not in ops
    assert 0x0D in ops and 0x08 in ops


def test_opens_in_rosbags(bag, rosbags_store):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg
    folder, sent = bag
    store = get_typestore(Stores.EMPTY)
    with Reader(folder) as r:
        conns = {c.topic: c for c in r.connections}
        assert {t: c.msgcount for t, c in conns.items()} == {t: N for t in sent}
        for c in r.connections:
            # rosbags parses the ros2msg schema text we stored (the full definition).
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        got = {t: [] for t in sent}
        for conn, stamp, raw in r.messages():
            got[conn.topic].append((stamp, raw))
            store.deserialize_cdr(raw, conn.msgtype)
        assert got == {t: [(m[0], m[2]) for m in msgs] for t, msgs in sent.items()}
        last = store.deserialize_cdr(got['/contact_force'][-1][1],
                                     'geometry_msgs/msg/WrenchStamped')
        assert last.wrench.force.z == 100.0 + N - 1
        assert last.header.frame_id == 'panhead'
        js = store.deserialize_cdr(got['/panhead/state'][7][1], 'sensor_msgs/msg/JointState')
        assert list(js.name) == ['panhead', 'frame']


def test_reads_bag_written_by_rosbags(tmp_path, rosbags_store):
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = rosbags_store
    folder = tmp_path / 'from_rosbags'
    inf = QosTime(9223372036, 854775807)
    offered = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE,
                  inf, inf, QosLiveliness.AUTOMATIC, inf, False)
    t = store.types
    sent = []
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/contact_force', 'geometry_msgs/msg/WrenchStamped',
                                typestore=store, offered_qos_profiles=[offered])
        jconn = w.add_connection('/panhead/state', 'sensor_msgs/msg/JointState',
                                 typestore=store)
        for i in range(50):
            msg = t['geometry_msgs/msg/WrenchStamped'](
                header=t['std_msgs/msg/Header'](
                    stamp=t['builtin_interfaces/msg/Time'](sec=i, nanosec=1), frame_id='f'),
                wrench=t['geometry_msgs/msg/Wrench'](
                    force=t['geometry_msgs/msg/Vector3'](x=1.0, y=2.0, z=float(i)),
                    torque=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=-float(i))))
            raw = bytes(store.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped'))
            w.write(conn, 1000 + i, raw)
            w.write(jconn, 1000 + i, joint_state_cdr(store, i))
            sent.append(raw)
    mcaps = list(folder.glob('*.mcap'))
    for path in (folder, mcaps[0]):
        with BagReader(path) as r:
            assert r.topics() == {'/contact_force': ('geometry_msgs/msg/WrenchStamped', 50),
                                  '/panhead/state': ('sensor_msgs/msg/JointState', 50)}
            assert [m[3] for m in r.messages('/contact_force')] == sent
            a = r.arrays('/contact_force')
            np.testing.assert_array_equal(a['force'][:, 2], np.arange(50.0))
            np.testing.assert_array_equal(a['torque'][:, 2], -np.arange(50.0))
            np.testing.assert_array_equal(a['stamp'], np.arange(50) * 1_000_000_000 + 1)
            assert a['frame_id'] == 'f'
            js = r.arrays('/panhead/state')
            assert js['name'] == ['panhead', 'frame']
            np.testing.assert_allclose(js['position'][:, 0], 0.01 * np.arange(50))
            assert r.offered_qos('/contact_force')[0]['reliability'] == 'reliable'
            msg = r.decoder('/contact_force')(sent[3])
            assert msg.wrench.force.z == 3.0


def test_fast_decoders_agree_with_generic(bag):
    folder, sent = bag
    with BagReader(folder) as r:
        w = r.arrays('/contact_force')
        assert w['force'].shape == (N, 3) and w['frame_id'] == 'panhead'
        np.testing.assert_array_equal(w['log_time'], [m[0] for m in sent['/contact_force']])
        odo = r.arrays('/train/odometry')
        js = r.arrays('/panhead/state')
        assert js['name'] == ['panhead', 'frame'] and js['effort'].shape == (N, 0)
        for i, (_, _t, msg) in enumerate(r.decoded_messages('/contact_force')):
            f, q = msg.wrench.force, msg.wrench.torque
            assert tuple(w['force'][i]) == (f.x, f.y, f.z)
            assert tuple(w['torque'][i]) == (q.x, q.y, q.z)
            assert w['stamp'][i] == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        for i, (_, _t, msg) in enumerate(r.decoded_messages('/train/odometry')):
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            assert tuple(odo['position'][i]) == (p.x, p.y, p.z)
            assert tuple(odo['orientation'][i]) == (o.x, o.y, o.z, o.w)
            v, a = msg.twist.twist.linear, msg.twist.twist.angular
            assert tuple(odo['linear'][i]) == (v.x, v.y, v.z)
            assert tuple(odo['angular'][i]) == (a.x, a.y, a.z)
        for i, (_, _t, msg) in enumerate(r.decoded_messages('/panhead/state')):
            assert tuple(js['position'][i]) == tuple(msg.position)
            assert tuple(js['velocity'][i]) == tuple(msg.velocity)


@pytest.mark.parametrize('chunked', [True, False])
def test_reads_plain_mcap_writer_files(tmp_path, chunked):
    """A bare .mcap from the mcap package's writer (lz4 chunks, or no chunks at all)."""
    from mcap.writer import CompressionType, Writer

    from panto_ros.bag import msgdefs
    path = tmp_path / 'plain.mcap'
    with open(path, 'wb') as f:
        w = Writer(f, compression=CompressionType.LZ4, use_chunking=chunked, chunk_size=1000)
        w.start(profile='ros2', library='test')
        sid = w.register_schema('geometry_msgs/msg/WrenchStamped', 'ros2msg',
                                msgdefs.full_definition('geometry_msgs/msg/WrenchStamped')
                                .encode())
        cid = w.register_channel('/f', 'cdr', sid)
        sent = [wrench_cdr(i) for i in range(40)]
        for i, cdr in enumerate(sent):
            w.add_message(cid, log_time=10 * i, data=cdr, publish_time=10 * i)
        w.finish()
    with BagReader(path) as r:
        assert not r.recovered
        assert r.topics() == {'/f': ('geometry_msgs/msg/WrenchStamped', 40)}
        assert [m[3] for m in r.messages()] == sent
        np.testing.assert_array_equal(r.arrays('/f')['log_time'], 10 * np.arange(40))


def test_out_of_order_log_times_come_out_sorted(tmp_path):
    # A multi-threaded recorder can append a message received a little earlier after a
    # later one; the reader yields log-time order, across chunks too.
    times = [50, 10, 40, 30, 20, 60, 90, 70, 80, 100] * 3
    times = [t + 1000 * (k // 10) for k, t in enumerate(times)]
    with BagWriter(tmp_path / 'ooo', chunk_size=300) as w:
        w.add_topic('/f', 'geometry_msgs/msg/WrenchStamped')
        for k, t in enumerate(times):
            w.write('/f', wrench_cdr(k), t)
    with BagReader(tmp_path / 'ooo') as r:
        logs = [m[2] for m in r.messages()]
        assert logs == sorted(times)
        a = r.arrays('/f')
        np.testing.assert_array_equal(a['log_time'], sorted(times))
        order = np.argsort(times, kind='stable')
        np.testing.assert_array_equal(a['force'][:, 2], 100.0 + order)


def test_generic_fallback_gives_the_same_arrays(bag, monkeypatch):
    from panto_ros.bag import decode
    folder, _ = bag
    with BagReader(folder) as r:
        fast = {t: r.arrays(t) for t in ('/contact_force', '/train/odometry',
                                         '/panhead/state')}

        def not_plain(*args):
            raise decode.NotPlainCDR()

        monkeypatch.setattr(decode, '_payload_positions', not_plain)
        for topic, want in fast.items():
            slow = r.arrays(topic)
            for key in ('log_time', 'stamp', 'force', 'torque', 'position', 'orientation',
                        'linear', 'angular', 'velocity'):
                if key in want:
                    np.testing.assert_array_equal(slow[key], want[key], err_msg=key)


def test_payloads_a_node_takes_decode_as_rclpy_decodes_them():
    """decode_payloads (the quality monitor's polled batches) against rclpy, field by field.

    Frame ids of every length from 0 to 8 bytes move the doubles through every
    alignment case; an XCDR2 payload is refused so the node falls back to rclpy.
    """
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message

    from panto_ros.bag.decode import NotPlainCDR, decode_payloads
    ws, od = [], []
    for k in range(9):
        m = WrenchStamped()
        m.header.frame_id = 'p' * k
        m.header.stamp.sec, m.header.stamp.nanosec = 1000 + k, 999_999_000 + k
        m.wrench.force.x, m.wrench.force.z, m.wrench.torque.y = -1.5 * k, 100.25 + k, 0.5 * k
        ws.append(serialize_message(m))
        o = Odometry()
        o.header.frame_id, o.child_frame_id = 't' * k, 'c' * (8 - k)
        o.header.stamp.sec = k
        o.pose.pose.position.x, o.pose.pose.orientation.w = 1e5 + 0.125 * k, 1.0
        o.twist.twist.linear.x = 83.3 + k
        od.append(serialize_message(o))
    a = decode_payloads('geometry_msgs/msg/WrenchStamped', ws)
    b = decode_payloads('nav_msgs/msg/Odometry', od)
    for k in range(9):
        m = deserialize_message(ws[k], WrenchStamped)
        assert a['stamp'][k] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert a['force'][k].tolist() == [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
        assert a['torque'][k].tolist() == [m.wrench.torque.x, m.wrench.torque.y,
                                           m.wrench.torque.z]
        o = deserialize_message(od[k], Odometry)
        assert b['stamp'][k] == o.header.stamp.sec * 10**9
        assert b['position'][k, 0] == o.pose.pose.position.x
        assert b['orientation'][k, 3] == 1.0
        assert b['linear'][k, 0] == o.twist.twist.linear.x
    xcdr2 = b'\x00\x07' + ws[0][2:]
    with pytest.raises(NotPlainCDR):
        decode_payloads('geometry_msgs/msg/WrenchStamped', [ws[1], xcdr2])
