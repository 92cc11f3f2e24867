"""``panto analyze`` on bags: project writer, independent writers, bad input, plots."""

import json
import warnings

import numpy as np
import pytest

from panto_ros import cli
from panto_ros.analysis.analyze import geometry_from_catenary
from panto_ros.bag.cdr import write_simulation_bag
from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics import quality
from panto_ros.physics.simulation import simulate

KEYS = ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
        'loss_of_contact_percent', 'distance', 'duration')


@pytest.fixture(scope='module')
def sim():
    line = load_catenary('monorail_rail')
    res = simulate(load_pantograph('monorail'), line, speed=80 / 3.6, distance=150.0,
                   record_states=True)
    return res, line


@pytest.fixture(scope='module')
def panto_bag(sim, tmp_path_factory):
    res, line = sim
    folder = tmp_path_factory.mktemp('bags') / 'run'
    write_simulation_bag(folder, res, geometry=geometry_from_catenary(line))
    return folder


def _json(capsys, *argv):
    rc = cli.main(['analyze', *map(str, argv), '--json', '--no-progress'])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if rc == 0 else None), out.err


def _close(got, want):
    for key in KEYS:
        assert got[key] == pytest.approx(getattr(want, key), rel=1e-9, abs=1e-9), key
    assert got['samples'] == want.samples
    assert got['loss_events'] == want.loss_events


def test_round_trip_panto_bag_equals_batch_report(sim, panto_bag, capsys):
    res, line = sim
    rc, doc, _ = _json(capsys, panto_bag, '--profile', 'monorail')
    assert rc == 0
    want = res.quality(20.0)  # the line's evaluation window, as the bag's geometry says
    q = doc['quality']
    assert q['window'] == list(line.evaluation_window())
    _close(q, want)
    assert doc['topics']['geometry'] == 'bag'
    assert doc['speed_kmh'] == pytest.approx(80.0, rel=1e-9)
    assert [c['name'] for c in q['checks']] == ['band_min', 'band_max', 'fm_optimum']
    # supports every 5 m passed at 80 km/h: the force's dominant frequency is 4.44 Hz
    assert doc['dominant_frequency_hz'] == pytest.approx(80 / 3.6 / 5.0,
                                                         abs=doc['spectrum_resolution_hz'])


def test_window_and_filter_options(sim, panto_bag, capsys):
    res, _ = sim
    rc, doc, _ = _json(capsys, panto_bag, '--window', 'none', '--no-filter')
    assert rc == 0
    _close(doc['quality'], quality.compute(res.force, res.position, time=res.time))
    rc, doc, _ = _json(capsys, panto_bag, '--window', '20:100', '--filter', '10')
    _close(doc['quality'], res.quality(10.0, (20.0, 100.0)))


def test_text_report_and_plots(panto_bag, tmp_path, capsys):
    rc = cli.main(['analyze', str(panto_bag), '--plot', str(tmp_path), '--no-progress'])
    out = capsys.readouterr().out
    assert rc == 0
    assert 'Fm' in out and 'limit checks' in out and 'dominant frequency' in out
    for name in ('contact_force', 'panhead', 'force_histogram', 'force_spectrum'):
        assert (tmp_path / f'{name}.png').read_bytes()[:4] == b'\x89PNG'


def test_speed_without_odometry(tmp_path, capsys):
    from panto_ros.bag import BagWriter, cdr
    t = np.arange(1, 5001) * 1e-3
    f = 100 + 10 * np.sin(2 * np.pi * 4.3 * t)
    with BagWriter(tmp_path / 'b') as w:
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        for row, ti in zip(cdr.wrench_stamped(np.round(t * 1e9).astype(np.int64), f), t):
            w.write('contact_force', row.tobytes(), int(ti * 1e9))
    rc, doc, err = _json(capsys, tmp_path / 'b')
    assert rc == 2 and 'train/odometry' in err and '--speed' in err
    assert 'contact_force (geometry_msgs/msg/WrenchStamped, 5000 msgs)' in err
    rc, doc, _ = _json(capsys, tmp_path / 'b', '--speed', '72')
    assert rc == 0
    x = 20.0 * (t - t[0])
    _close(doc['quality'], quality.compute(f, x, time=t, filter_hz=20.0, fs=1000.0))
    assert doc['speed_source'] == 'given'
    assert doc['dominant_frequency_hz'] == pytest.approx(4.3, abs=0.2)


def _rosbags_bag(folder, res, n, storage='mcap'):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cf = w.add_connection('/contact_force', 'geometry_msgs/msg/WrenchStamped',
                              typestore=store)
        od = w.add_connection('/train/odometry', 'nav_msgs/msg/Odometry', typestore=store)
        for i in range(n):
            ns = int(round(res.time[i] * 1e9))
            hdr = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
                sec=ns // 10**9, nanosec=ns % 10**9), frame_id='panhead')
            v3 = T['geometry_msgs/msg/Vector3']
            msg = T['geometry_msgs/msg/WrenchStamped'](header=hdr, wrench=T[
                'geometry_msgs/msg/Wrench'](force=v3(x=0.0, y=0.0, z=float(res.force[i])),
                                            torque=v3(x=0.0, y=0.0, z=0.0)))
            w.write(cf, ns, bytes(store.serialize_cdr(msg, msg.__msgtype__)))
            pose = T['geometry_msgs/msg/PoseWithCovariance'](
                pose=T['geometry_msgs/msg/Pose'](
                    position=T['geometry_msgs/msg/Point'](x=float(res.position[i]), y=0.0,
                                                          z=0.0),
                    orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                  w=1.0)),
                covariance=np.zeros(36))
            twist = T['geometry_msgs/msg/TwistWithCovariance'](
                twist=T['geometry_msgs/msg/Twist'](linear=v3(x=res.speed, y=0.0, z=0.0),
                                                   angular=v3(x=0.0, y=0.0, z=0.0)),
                covariance=np.zeros(36))
            odo = T['nav_msgs/msg/Odometry'](header=hdr, child_frame_id='train', pose=pose,
                                             twist=twist)
            w.write(od, ns, bytes(store.serialize_cdr(odo, odo.__msgtype__)))


def test_bag_from_rosbags_writer_and_bare_mcap(sim, tmp_path, capsys):
    res, line = sim
    n = 3000
    folder = tmp_path / 'rb'
    _rosbags_bag(folder, res, n)
    want = quality.compute(res.force[:n], res.position[:n], time=res.time[:n],
                           filter_hz=20.0, fs=1000.0)
    for path in (folder, next(folder.glob('*.mcap'))):
        rc, doc, err = _json(capsys, path)
        assert rc == 0, err
        assert doc['topics']['force'] == '/contact_force'  # ros2 bag's absolute names
        assert doc['topics']['geometry'] is None
        _close(doc['quality'], want)
    # supports and the evaluation window from a catenary config instead of the bag
    rc, doc, _ = _json(capsys, folder, '--catenary', 'monorail_rail')
    assert doc['topics']['geometry'] == 'catenary config'
    assert doc['quality']['window'] == list(line.evaluation_window())


def test_missing_topic_lists_topics_and_types(panto_bag, capsys):
    rc, _, err = _json(capsys, panto_bag, '--force-topic', 'load_cell')
    assert rc == 2
    assert "no topic 'load_cell'" in err
    for topic, typ in (('contact_force', 'geometry_msgs/msg/WrenchStamped'),
                       ('train/odometry', 'nav_msgs/msg/Odometry'),
                       ('panhead/state', 'sensor_msgs/msg/JointState'),
                       ('line/geometry', 'std_msgs/msg/String')):
        assert f'{topic} ({typ},' in err


def test_wrong_type_for_topic(panto_bag, capsys):
    rc, _, err = _json(capsys, panto_bag, '--force-topic', 'panhead/state')
    assert rc == 2 and 'not geometry_msgs/msg/WrenchStamped' in err


def test_not_an_mcap_and_empty_file(tmp_path, capsys):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'this is not a bag at all' * 10)
    rc, _, err = _json(capsys, junk)
    assert rc == 2 and 'not an MCAP' in err
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    rc, _, err = _json(capsys, empty)
    assert rc == 2 and 'empty' in err
    rc, _, err = _json(capsys, tmp_path / 'nothing_here')
    assert rc == 2 and 'no such bag' in err


def test_truncated_bag_reads_complete_chunks_with_warning(sim, tmp_path, capsys):
    res, line = sim
    folder = tmp_path / 'killed'
    write_simulation_bag(folder, res, geometry=geometry_from_catenary(line))
    mcap = next(folder.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * 0.6)])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        rc, doc, err = _json(capsys, folder, '--window', 'none')
    assert rc == 0
    assert 'warning' in err and 'recovered' in err
    assert doc['recovered'] is True and doc['warnings']
    n = doc['quality']['samples']
    assert 0 < n < res.time.size
    want = quality.compute(res.force[:n], res.position[:n], time=res.time[:n],
                           filter_hz=20.0, fs=1000.0)
    _close(doc['quality'], want)


def test_force_stamps_all_zero_fall_back_to_log_time(tmp_path, capsys):
    from panto_ros.bag import BagWriter, cdr
    n = 2000
    t = np.arange(1, n + 1) * 1e-3
    f = 80 + 5 * np.cos(2 * np.pi * 2.0 * t)
    with BagWriter(tmp_path / 'z') as w:
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        for row, ti in zip(cdr.wrench_stamped(np.zeros(n, dtype=np.int64), f), t):
            w.write('contact_force', row.tobytes(), int(round(ti * 1e9)))
    rc, doc, _ = _json(capsys, tmp_path / 'z', '--speed', '36', '--no-filter')
    assert rc == 0
    assert 'log time' in doc['time_source']['contact_force']
    _close(doc['quality'], quality.compute(f, 10.0 * (t - t[0]), time=t))


def test_odometry_slower_than_force_is_interpolated(sim, tmp_path, capsys):
    from panto_ros.bag import BagWriter, cdr
    res, line = sim
    stamp = np.round(res.time * 1e9).astype(np.int64)
    fw = cdr.wrench_stamped(stamp, res.force)
    od = cdr.odometry(stamp, res.position, np.full(stamp.size, res.speed))
    with BagWriter(tmp_path / 'slow_odo', chunk_size=64 * 1024) as w:
        w.add_topic('/contact_force', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('/train/odometry', 'nav_msgs/msg/Odometry')
        for i in range(stamp.size):
            w.write('/contact_force', fw[i].tobytes(), int(stamp[i]))
            if i % 10 == 0:  # 100 Hz odometry against 1 kHz force
                w.write('/train/odometry', od[i].tobytes(), int(stamp[i]))
    rc, doc, err = _json(capsys, tmp_path / 'slow_odo', '--catenary', 'monorail_rail')
    assert rc == 0, err
    _close(doc['quality'], res.quality(20.0))  # constant speed: interpolation is exact


def test_big_endian_payloads_use_the_generic_decoder(tmp_path, capsys):
    import struct

    from panto_ros.bag import BagWriter
    n = 600
    t = np.arange(1, n + 1) * 1e-3
    f = 90 + 3 * np.sin(2 * np.pi * 5.0 * t)
    with BagWriter(tmp_path / 'be') as w:
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        for ti, fi in zip(t, f):
            ns = int(round(ti * 1e9))
            body = struct.pack('>iI', ns // 10**9, ns % 10**9) + struct.pack('>I', 2) + b'p\x00'
            body += b'\x00' * ((-len(body)) % 8) + struct.pack('>6d', 0, 0, fi, 0, 0, 0)
            w.write('contact_force', b'\x00\x00\x00\x00' + body, ns)  # CDR big endian
    rc, doc, err = _json(capsys, tmp_path / 'be', '--speed', '36')
    assert rc == 0, err
    _close(doc['quality'], quality.compute(f, 10.0 * (t - t[0]), time=t, filter_hz=20.0,
                                           fs=1000.0))


def _damage_chunk(folder, number, back=30):
    """Flip a byte near the end of chunk ``number``; return its chunk index record."""
    from mcap.reader import SeekingReader
    path = next(folder.glob('*.mcap'))
    with open(path, 'rb') as fh:
        chunks = SeekingReader(fh).get_summary().chunk_indexes
    ci = chunks[number]
    data = bytearray(path.read_bytes())
    data[ci.chunk_start_offset + ci.chunk_length - back] ^= 0xFF
    path.write_bytes(bytes(data))
    return ci, len(chunks)


def test_damaged_chunk_is_reported_and_the_rest_analysed(sim, tmp_path, capsys):
    res, line = sim
    folder = tmp_path / 'damaged'
    stamp = np.round(res.time * 1e9).astype(np.int64)
    from panto_ros.bag import BagWriter, cdr
    fw = cdr.wrench_stamped(stamp, res.force)
    od = cdr.odometry(stamp, res.position, np.full(stamp.size, res.speed))
    with BagWriter(folder, chunk_size=64 * 1024) as w:
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('train/odometry', 'nav_msgs/msg/Odometry')
        for i in range(stamp.size):
            w.write('contact_force', fw[i].tobytes(), int(stamp[i]))
            w.write('train/odometry', od[i].tobytes(), int(stamp[i]))
    ci, n_chunks = _damage_chunk(folder, 3)
    assert n_chunks > 5
    lost = (stamp >= ci.message_start_time) & (stamp <= ci.message_end_time)
    assert 0 < lost.sum() < stamp.size
    rc, doc, err = _json(capsys, folder, '--window', 'none')
    assert rc == 0, err
    assert 'Traceback' not in err and f'chunk 3 at byte {ci.chunk_start_offset}' in err
    integ = doc['integrity']
    assert integ['intact'] is False and integ['damaged_chunks'] == 1
    assert integ['force_messages_lost'] == int(lost.sum())
    (chunk,) = [d for d in integ['damaged_regions'] if d['region'] == 'chunk']
    assert chunk['chunk'] == 3 and chunk['offset'] == ci.chunk_start_offset
    assert chunk['start_ns'] == ci.message_start_time and chunk['end_ns'] == ci.message_end_time
    assert chunk['lost_by_topic'] == {'contact_force': int(lost.sum()),
                                      'train/odometry': int(lost.sum())}
    assert doc['samples_total'] == stamp.size - lost.sum()
    assert doc['gaps'] == 1  # the skipped chunk leaves one gap in the force stamps
    assert any('data lost' in w for w in doc['warnings'])
    # The intact chunks, unchanged: the report equals the batch one on the kept samples.
    keep = ~lost
    want = quality.compute(res.force[keep], res.position[keep], time=res.time[keep],
                           filter_hz=20.0, fs=1000.0)
    for key in ('fm', 'max', 'min', 'distance'):
        assert doc['quality'][key] == pytest.approx(getattr(want, key), rel=1e-6), key
    assert cli.main(['analyze', str(folder), '--no-progress', '--strict']) == 3
    out = capsys.readouterr()
    assert 'integrity: DAMAGED' in out.out and '--strict' in out.err
    assert 'Traceback' not in out.err


def test_intact_bag_reports_integrity_and_strict_passes(panto_bag, capsys):
    rc, doc, err = _json(capsys, panto_bag, '--strict')
    assert rc == 0, err
    assert doc['integrity']['intact'] is True and doc['integrity']['messages_lost'] == 0
    assert doc['gaps'] == 0
    assert doc['runs']['more_than_one_run'] is False


def _two_run_bag(folder, res, offset_s, run_ids=('run-a', 'run-b'), resends=0):
    """Interleave two runs (the second ``offset_s`` later in wall time) in one bag."""
    import json as _json_mod

    from panto_ros.bag import BagWriter, cdr, qos
    stamp = np.round(res.time * 1e9).astype(np.int64)
    fw = cdr.wrench_stamped(stamp, res.force)
    od = cdr.odometry(stamp, res.position, np.full(stamp.size, res.speed))
    shift = int(offset_s * 1e9)
    publishers = [qos.profile() for rid in run_ids if rid is not None]
    events = [(int(stamp[i]), 0, i) for i in range(stamp.size)]
    if run_ids[1] is not None:
        events += [(int(stamp[i]) + shift, 1, i) for i in range(stamp.size)]
    for k in range(resends):  # a re-send repeats the unanswered sample right after it
        i = 100 + 500 * k
        events.append((int(stamp[i]) + 1, 0, i))
    events.sort()
    with BagWriter(folder) as w:
        w.add_topic('line/geometry', 'std_msgs/msg/String')
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped', publishers)
        w.add_topic('train/odometry', 'nav_msgs/msg/Odometry')
        for run, rid in enumerate(run_ids):
            if rid is not None:
                w.write('line/geometry', cdr.string(_json_mod.dumps(
                    {'run_id': rid, 'supports': [0.0, 5.0]})), run * shift)
        for log, _, i in events:
            w.write('contact_force', fw[i].tobytes(), log)
            w.write('train/odometry', od[i].tobytes(), log)


def test_two_runs_in_one_bag_are_warned(sim, tmp_path, capsys):
    res, _ = sim
    _two_run_bag(tmp_path / 'two', res, 0.3)
    rc, doc, err = _json(capsys, tmp_path / 'two')
    assert rc == 0, err
    runs = doc['runs']
    assert runs['more_than_one_run'] is True
    assert runs['geometry_messages'] == 2 and runs['run_ids'] == ['run-a', 'run-b']
    assert runs['force_stamps_backward'] > res.time.size // 2
    assert runs['force_publishers'] == 2 and any('2 publishers' in r for r in runs['reasons'])
    assert 'more than one run' in err
    assert cli.main(['analyze', str(tmp_path / 'two'), '--no-progress']) == 0
    assert 'MORE THAN ONE RUN' in capsys.readouterr().out


def test_one_run_with_resends_is_not_two_runs(sim, tmp_path, capsys):
    res, _ = sim
    _two_run_bag(tmp_path / 'one', res, 0.0, run_ids=('run-a', None), resends=5)
    rc, doc, err = _json(capsys, tmp_path / 'one')
    assert rc == 0, err
    runs = doc['runs']
    assert runs['force_stamps_repeated'] == 5 and runs['force_stamps_backward'] == 0
    assert runs['more_than_one_run'] is False and runs['reasons'] == []
    assert runs['force_publishers'] == 1
    assert 'more than one run' not in err


def test_a_bag_of_two_pantographs_is_analysed_per_pantograph(tmp_path, capsys):
    """``panto analyze`` of a two-pantograph run: one report each, the run's verdict.

    The bag is written as a run records it: each pantograph's t0 sample (stamp 0) is
    re-sent during the handshake and sits alone in the first chunk. That chunk once
    made the analysis take the topic as unstamped and time it by log times.
    """
    from panto_ros.bag import BagWriter
    from panto_ros.bag.cdr import odometry, string, wrench_stamped
    line = load_catenary('simple')
    panto = load_pantograph('en50318_reference')
    speed, spacing = 250 / 3.6, 120.0
    batch = simulate(None, line, speed=speed, distance=300.0, x0=spacing,
                     pantographs=[panto, load_pantograph('en50318_reference')],
                     spacing=spacing)
    folder = tmp_path / 'pair'
    with BagWriter(folder) as w:
        w.add_topic('line/geometry', 'std_msgs/msg/String')
        w.write('line/geometry', string(json.dumps(geometry_from_catenary(line))), 0)
        for i in (1, 2):
            w.add_topic(f'/pantograph_{i}/contact_force', 'geometry_msgs/msg/WrenchStamped')
            w.add_topic(f'/pantograph_{i}/train/odometry', 'nav_msgs/msg/Odometry')
        for k in range(3):                       # the handshake's t0 re-sends
            for i, r in enumerate(batch.pantographs, start=1):
                w.write(f'/pantograph_{i}/contact_force',
                        wrench_stamped([0], [r.initial_force])[0].tobytes(), 1000 + k)
        w.flush()                                # a chunk of zero stamps alone
        for i, r in enumerate(batch.pantographs, start=1):
            stamp = np.round(r.time * 1e9).astype(np.int64)
            forces = wrench_stamped(stamp, r.force)
            odos = odometry(stamp, r.position, np.full(stamp.size, speed))
            for n in range(stamp.size):
                log = 10_000 + int(stamp[n]) // 3  # log times on another clock
                w.write(f'/pantograph_{i}/contact_force', forces[n].tobytes(), log)
                w.write(f'/pantograph_{i}/train/odometry', odos[n].tobytes(), log)
    def expected(r):
        # The bag's t0 sample counts too (placed on the track where the odometry puts
        # t = 0), as in a recorded run; the batch result starts at t1.
        dt = r.time[1] - r.time[0]
        return quality.compute(np.r_[r.initial_force, r.force],
                               np.r_[r.position[0] - speed * dt, r.position],
                               time=np.r_[0.0, r.time], filter_hz=20.0, fs=1.0 / dt,
                               window=line.evaluation_window())

    rc, doc, err = _json(capsys, folder)
    assert rc == 0, err
    assert [p['index'] for p in doc['pantographs']] == [1, 2]
    for part, r in zip(doc['pantographs'], batch.pantographs):
        assert part['time_source'][part['topics']['force']] == 'header.stamp'
        _close(part['quality'], expected(r))
    # The leading pantograph's t0 lies inside the window: it is a sample of the run.
    assert doc['pantographs'][0]['quality']['samples'] == expected(batch.pantographs[0]).samples
    verdicts = [p['verdict'] for p in doc['pantographs']]
    assert doc['verdict'] == ('passed' if verdicts == ['passed', 'passed'] else doc['verdict'])
    assert doc['notes'][-1].endswith(f'pantograph 1 {verdicts[0]}, pantograph 2 {verdicts[1]}')
    # One of them alone, by number; and the text form names both and the run's verdict.
    rc, one, _ = _json(capsys, folder, '--pantograph', '2')
    assert one['topics']['force'] == '/pantograph_2/contact_force'
    _close(one['quality'], expected(batch.pantographs[1]))
    assert cli.main(['analyze', str(folder), '--no-progress']) == 0
    text = capsys.readouterr().out
    assert 'pantograph 1:' in text and 'pantograph 2:' in text and 'run verdict:' in text
