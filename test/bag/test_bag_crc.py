"""Every CRC of a bag is checked: byte flips in every region of a bag (issue 11).

Each damaged bag either gives a clear BagError naming the file and the region, or is read
with every intact chunk recovered, the loss reported (chunk, offset, time range, messages)
and the recovered samples equal to the originals: never a traceback, never silently
changed data.
"""

import json
import struct
import warnings

import numpy as np
import pytest

from panto_ros.bag import BagCorruptionWarning, BagError, BagReader, BagWriter, cdr
from panto_ros.bag.framing import FOOTER, MAGIC, OP_FOOTER

N = 3000
T0 = 1_000_000_000


def _original():
    stamp = T0 + np.arange(N, dtype=np.int64) * 1_000_000
    force = 100.0 + 10.0 * np.sin(np.arange(N) * 0.01)
    x = np.arange(N) * 0.02
    return stamp, force, x


def _write(folder, compression='zstd'):
    stamp, force, x = _original()
    with BagWriter(folder, chunk_size=16 * 1024, compression=compression) as w:
        w.add_topic('line/geometry', 'std_msgs/msg/String')
        w.write('line/geometry', cdr.string(json.dumps({'supports': [0.0, 50.0]})), T0)
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('train/odometry', 'nav_msgs/msg/Odometry')
        fw = cdr.wrench_stamped(stamp, force)
        od = cdr.odometry(stamp, x, np.full(N, 20.0))
        for i in range(N):
            w.write('contact_force', fw[i].tobytes(), int(stamp[i]))
            w.write('train/odometry', od[i].tobytes(), int(stamp[i]))
    return folder / f'{folder.name}_0.mcap'


def _layout(path):
    """Byte ranges of the regions of an MCAP file written by BagWriter."""
    from mcap.reader import SeekingReader
    data = path.read_bytes()
    with open(path, 'rb') as f:
        summary = SeekingReader(f).get_summary()
    footer_pos = len(data) - FOOTER.size - len(MAGIC)
    op, _, s_start, so_start, _ = FOOTER.unpack_from(data, footer_pos)
    assert op == OP_FOOTER
    cis = summary.chunk_indexes
    mid = cis[len(cis) // 2]
    (hlen,) = struct.unpack_from('<Q', data, 9)
    return {
        'header magic': (0, 8),
        'header record': (8, 17 + hlen),
        'chunk record header': (mid.chunk_start_offset, mid.chunk_start_offset + 9 + 32),
        'chunk compressed data': (mid.chunk_start_offset + 60,
                                  mid.chunk_start_offset + mid.chunk_length),
        'message index': (mid.chunk_start_offset + mid.chunk_length,
                          mid.chunk_start_offset + mid.chunk_length + mid.message_index_length),
        'summary section': (s_start, so_start),
        'summary offsets': (so_start, footer_pos),
        'footer': (footer_pos, footer_pos + FOOTER.size),
        'trailing magic': (len(data) - 8, len(data)),
    }, cis


def _flip(path, pos, mask=0xFF):
    data = bytearray(path.read_bytes())
    data[pos] ^= mask
    path.write_bytes(bytes(data))


def _read(path):
    """Read what the bag gives; return (error text or None, force arrays, odometry, reader)."""
    stamp, force, x = _original()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        try:
            reader = BagReader(path)
        except BagError as exc:
            return str(exc), None, None, None, caught
        with reader:
            try:
                fw = reader.arrays('contact_force')
                od = reader.arrays('train/odometry')
            except BagError as exc:
                return str(exc), None, None, reader, caught
    return None, fw, od, reader, caught


def _assert_sound(path, closed=True):
    """Check the invariant: a clear error, or intact chunks recovered, the loss reported."""
    stamp, force, x = _original()
    err, fw, od, reader, caught = _read(path)
    if err is not None:
        assert str(path.name) in err, err
        return 'error', err
    # Recovered samples are the originals at their stamps (never silently changed).
    k = np.searchsorted(stamp, fw['stamp'])
    assert np.all(k < N) and np.array_equal(stamp[k], fw['stamp'])
    np.testing.assert_array_equal(fw['force'][:, 2], force[k])
    np.testing.assert_array_equal(fw['log_time'], fw['stamp'])  # log time = stamp here
    j = np.searchsorted(stamp, od['stamp'])
    assert np.all(j < N) and np.array_equal(stamp[j], od['stamp'])
    np.testing.assert_array_equal(od['position'][:, 0], x[j])
    damage = reader.damage
    missing = N - fw['stamp'].size
    if not damage:
        assert missing == 0 and od['stamp'].size == N  # nothing lost, nothing to report
    lost = [d.lost.get('contact_force', 0) for d in damage
            if d.region == 'chunk' and d.lost is not None]
    if closed and missing and all(d.lost is not None for d in damage if d.region == 'chunk'):
        assert sum(lost) == missing
    if damage:
        assert any(issubclass(w.category, BagCorruptionWarning) for w in caught)
    return 'recovered', damage, missing


@pytest.fixture
def bag(tmp_path):
    path = _write(tmp_path / 'crc')
    return path


def test_intact_bag_has_no_damage(bag):
    outcome = _assert_sound(bag)
    assert outcome == ('recovered', [], 0)


@pytest.mark.parametrize('region', [
    'header magic', 'header record', 'chunk record header', 'chunk compressed data',
    'message index', 'summary section', 'summary offsets', 'footer', 'trailing magic'])
def test_byte_flip_in_every_region(tmp_path, region):
    for k in range(5):
        path = _write(tmp_path / f'flip{k}')
        a, b = _layout(path)[0][region]  # per file: the folder name shifts the layout
        pos = a + (b - 1 - a) * k // 4
        _flip(path, pos)
        outcome = _assert_sound(path)
        if region == 'header magic':
            assert outcome[0] == 'error' and 'magic' in outcome[1]
            continue
        assert outcome[0] == 'recovered', (region, pos, outcome)
        _, damage, missing = outcome
        assert damage, f'{region} byte {pos}: flip not reported'
        text = ' '.join(str(d) for d in damage)
        assert path.name in text
        if region in ('chunk compressed data',):
            chunks = [d for d in damage if d.region == 'chunk']
            assert len(chunks) == 1 and missing > 0
            d = chunks[0]
            assert d.offset == a - 60 and d.start_ns is not None and d.end_ns >= d.start_ns
            assert d.lost['contact_force'] == missing
        if region in ('message index', 'summary section', 'summary offsets', 'footer',
                      'trailing magic', 'header record'):
            assert missing == 0, (region, pos, [str(d) for d in damage])


def test_chunk_crc_in_uncompressed_chunk(tmp_path):
    # Without compression a flipped payload byte decompresses "fine": only the CRC sees it.
    path = _write(tmp_path / 'plain', compression='none')
    _, cis = _layout(path)
    ci = cis[3]
    _flip(path, ci.chunk_start_offset + ci.chunk_length - 20, 0x01)
    outcome, damage, missing = _assert_sound(path)
    assert outcome == 'recovered'
    (d,) = [d for d in damage if d.region == 'chunk']
    assert d.chunk == 3 and 'CRC mismatch' in d.detail and d.lost['contact_force'] == missing
    assert missing > 0 and d.start_ns == ci.message_start_time


def test_sixty_four_random_bytes(tmp_path):
    rng = np.random.default_rng(11)
    for k in range(12):
        path = _write(tmp_path / f'rnd{k}')
        data = bytearray(path.read_bytes())
        pos = int(rng.integers(0, len(data) - 64))
        data[pos:pos + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
        path.write_bytes(bytes(data))
        outcome = _assert_sound(path)
        if outcome[0] == 'recovered':
            assert outcome[1], f'64 random bytes at {pos} not reported'


def test_summary_damage_falls_back_to_scanning_corrupt_chunks_too(tmp_path):
    path = _write(tmp_path / 'both')
    regions, cis = _layout(path)
    _flip(path, (regions['summary section'][0] + regions['summary section'][1]) // 2)
    _flip(path, cis[2].chunk_start_offset + 100)
    outcome, damage, missing = _assert_sound(path)
    assert outcome == 'recovered' and missing > 0
    assert {d.region for d in damage} >= {'summary', 'chunk'}
    (d,) = [d for d in damage if d.region == 'chunk']
    assert d.chunk == 2 and d.offset == cis[2].chunk_start_offset


def test_attachment_crc_is_checked(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / 'att.mcap'
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start()
        w.add_attachment(1, 1, 'calibration.txt', 'text/plain', b'k = 1234 N/m' * 10)
        w.finish()
    data = bytearray(path.read_bytes())
    pos = data.index(b'k = 1234')
    data[pos] ^= 0x20
    path.write_bytes(bytes(data))
    with pytest.warns(BagCorruptionWarning, match='attachment'):
        reader = BagReader(path)
    with reader:
        assert [d.region for d in reader.damage if d.region == 'attachment'] == ['attachment']


def test_verify_reads_every_chunk(bag):
    _, cis = _layout(bag)
    _flip(bag, cis[-2].chunk_start_offset + 80)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagCorruptionWarning)
        with BagReader(bag) as reader:
            damage = reader.verify()
    chunks = [d for d in damage if d.region == 'chunk']
    assert [d.chunk for d in chunks] == [len(cis) - 2]
    assert chunks[0].messages_lost > 0


def test_killed_writer_recovery_skips_a_damaged_chunk_and_reads_on(tmp_path):
    path = _write(tmp_path / 'killed')
    _, cis = _layout(path)
    last = cis[-2]
    data = bytearray(path.read_bytes())
    # As a killed writer leaves it: complete chunks (and their indexes), then a torn one.
    cut = last.chunk_start_offset + last.chunk_length + last.message_index_length + 50
    data = data[:cut]
    data[cis[2].chunk_start_offset + 100] ^= 0xFF
    path.write_bytes(bytes(data))
    outcome, damage, missing = _assert_sound(path, closed=False)
    assert outcome == 'recovered'
    (d,) = [d for d in damage if d.region == 'chunk']
    assert d.chunk == 2 and d.offset == cis[2].chunk_start_offset
    # The chunks after the damaged one are recovered too: only chunk 2 and the torn
    # tail are missing.
    stamp, _, _ = _original()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        with BagReader(path) as reader:
            got = reader.arrays('contact_force')['stamp']
    assert got.max() >= last.message_start_time
    lost_range = (stamp >= cis[2].message_start_time) & (stamp <= cis[2].message_end_time)
    assert not np.isin(stamp[lost_range], got).any()
    assert d.lost['contact_force'] == lost_range.sum()


@pytest.mark.parametrize('compression', ['lz4', 'zstd'])
def test_decompression_errors_are_chunk_damage(tmp_path, compression):
    path = _write(tmp_path / compression, compression=compression)
    _, cis = _layout(path)
    ci = cis[4]
    # Damage the frame header of the compressed records (just after the chunk header).
    start = ci.chunk_start_offset + 9 + 8 * 3 + 4 + 4 + len(compression) + 8
    data = bytearray(path.read_bytes())
    data[start:start + 4] = b'\xde\xad\xbe\xef'
    path.write_bytes(bytes(data))
    outcome, damage, missing = _assert_sound(path)
    assert outcome == 'recovered' and missing > 0
    (d,) = [d for d in damage if d.region == 'chunk']
    assert d.chunk == 4 and ('decompression failed' in d.detail or 'CRC' in d.detail)
    assert d.lost['contact_force'] == missing
