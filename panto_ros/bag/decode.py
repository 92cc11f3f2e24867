"""Decoding CDR payloads: a generic decoder and fast vectorised ones for hot types.

The generic decoder is mcap_ros2's decoder (its public ``DecoderFactory``) built from
the bag's ``ros2msg`` schema (any type, one Python object per message). The fast
decoders read whole chunks of ``geometry_msgs/msg/WrenchStamped``, ``nav_msgs/msg/Odometry`` and
``sensor_msgs/msg/JointState`` into numpy arrays without a Python object per message: the
CDR layout (XCDR1, little endian, as Fast DDS sends it for these plain types; alignment
relative to the byte after the 4-byte encapsulation header) is walked with array
arithmetic on the message offsets of each chunk. Payloads in another encapsulation fall
back to the generic decoder.

Every ``read_*`` function returns a dict of arrays in log-time order: ``log_time`` (int64
ns, when the recorder received the message), ``stamp`` (int64 ns, header stamp) and the
type's fields.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from panto_ros.bag.errors import BagError
from panto_ros.bag.framing import MSG_DATA_OFFSET

if TYPE_CHECKING:
    from panto_ros.bag.reader import BagReader

_CDR_LE = 0x0100  # bytes 00 01 read as little-endian uint16


def generic_decoder(name: str, encoding: str, data: bytes) -> Callable[[bytes], Any]:
    """Return cdr bytes -> object for a type with a ``ros2msg`` schema (mcap_ros2)."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory, McapROS2DecodeError
    if encoding != 'ros2msg':
        raise BagError(f'cannot decode {name}: schema encoding {encoding!r} is not ros2msg')
    try:
        dec = DecoderFactory().decoder_for('cdr', Schema(id=0, name=name, encoding=encoding,
                                                          data=bytes(data)))
    except (McapROS2DecodeError, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f'cannot decode {name}: its schema did not parse ({exc})') from None
    if dec is None:
        raise BagError(f'cannot decode {name}: mcap_ros2 has no decoder for it')
    return dec


# ---------------------------------------------------------------------- array helpers
def _u32(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    b = buf[pos[:, None] + np.arange(4)]
    return b.view('<u4').reshape(-1).astype(np.int64)


def _i32(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    b = buf[pos[:, None] + np.arange(4)]
    return b.view('<i4').reshape(-1).astype(np.int64)


def _f64(buf: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """Gather ``n`` consecutive float64 at each position: array (len(pos), n)."""
    b = buf[pos[:, None] + np.arange(8 * n)]
    return np.ascontiguousarray(b).view('<f8').reshape(len(pos), n)


def _align(pos: np.ndarray, body: np.ndarray, k: int) -> np.ndarray:
    rel = pos - body
    return body + ((rel + (k - 1)) & ~(k - 1))


def _string_end(buf: np.ndarray, pos: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Skip a CDR string at 4-aligned ``pos``: return the position after it."""
    pos = _align(pos, body, 4)
    return pos + 4 + _u32(buf, pos)


def _read_str(raw: bytes, pos: int) -> str:
    n = int.from_bytes(raw[pos:pos + 4], 'little')
    return raw[pos + 4:pos + 4 + max(n - 1, 0)].decode('utf-8', 'replace')


def _payload_positions(buf: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (body start, payload end) per message, checking little-endian CDR."""
    data = offsets + MSG_DATA_OFFSET
    rec_len = buf[(offsets + 1)[:, None] + np.arange(8)].view('<u8').reshape(-1)
    end = offsets + 9 + rec_len.astype(np.int64)
    enc = buf[data[:, None] + np.arange(2)].view('<u2').reshape(-1)
    if np.any(enc != _CDR_LE):
        raise NotPlainCDR()
    return data + 4, end


class NotPlainCDR(Exception):
    """Payloads not in plain little-endian CDR: use the generic decoder."""




def _stamp(buf: np.ndarray, body: np.ndarray) -> np.ndarray:
    return _i32(buf, body) * 1_000_000_000 + _u32(buf, body + 4)


# ---------------------------------------------------------------------- per-type blocks
def _wrench_block(buf: np.ndarray, body: np.ndarray,
                  end: np.ndarray) -> dict[str, np.ndarray]:
    p = _string_end(buf, body + 8, body)  # header.frame_id
    p = _align(p, body, 8)
    if np.any(p + 48 > end):
        raise BagError('WrenchStamped payload shorter than its layout')
    w = _f64(buf, p, 6)
    return {'stamp': _stamp(buf, body), 'force': w[:, :3], 'torque': w[:, 3:]}


def _odometry_block(buf: np.ndarray, body: np.ndarray,
                    end: np.ndarray) -> dict[str, np.ndarray]:
    p = _string_end(buf, body + 8, body)  # header.frame_id
    p = _string_end(buf, p, body)  # child_frame_id
    p = _align(p, body, 8)
    if np.any(p + 8 * (7 + 36 + 6 + 36) > end):
        raise BagError('Odometry payload shorter than its layout')
    pose = _f64(buf, p, 7)
    twist = _f64(buf, p + 8 * (7 + 36), 6)
    return {'stamp': _stamp(buf, body), 'position': pose[:, :3], 'orientation': pose[:, 3:],
            'linear': twist[:, :3], 'angular': twist[:, 3:]}


def _joint_state_block(buf: np.ndarray, body: np.ndarray,
                       end: np.ndarray) -> dict[str, Any]:
    p = _string_end(buf, body + 8, body)  # header.frame_id
    p = _align(p, body, 4)
    n_names = _u32(buf, p)
    names_start = p
    p = p + 4
    for k in range(int(n_names.max(initial=0))):
        has = k < n_names
        p = np.where(has, _string_end(buf, np.where(has, p, body), body), p)
    names_end = p
    out: dict[str, Any] = {'stamp': _stamp(buf, body)}
    for fld in ('position', 'velocity', 'effort'):
        p = _align(p, body, 4)
        count = _u32(buf, p)
        p = p + 4
        start = _align(p, body, 8)
        n = int(count[0]) if len(count) else 0
        if np.any(count != n):
            raise BagError(f'JointState {fld} length changes within the topic; '
                           f'use the generic decoder')
        out[fld] = _f64(buf, start, n) if n else np.zeros((len(p), 0))
        p = np.where(count > 0, start + 8 * count, p)
    if np.any(p > end):
        raise BagError('JointState payload shorter than its layout')
    out['_names'] = (names_start, names_end, body)
    return out


_FAST = {
    'geometry_msgs/msg/WrenchStamped': _wrench_block,
    'nav_msgs/msg/Odometry': _odometry_block,
    'sensor_msgs/msg/JointState': _joint_state_block,
}


def _generic_rows(reader: BagReader, topic: str, typ: str) -> dict[str, Any]:
    """Slow path (non-plain CDR): the generic decoder, one message at a time."""
    dec = reader.decoder(topic)
    cols: dict[str, list] = {}
    logs = []
    for _, log, msg in reader.decoded_messages(topic):
        logs.append(log)
        h = msg.header
        row: dict[str, Any] = {'stamp': h.stamp.sec * 1_000_000_000 + h.stamp.nanosec}
        if typ.endswith('WrenchStamped'):
            f, t = msg.wrench.force, msg.wrench.torque
            row.update(force=(f.x, f.y, f.z), torque=(t.x, t.y, t.z))
        elif typ.endswith('Odometry'):
            ps, tw = msg.pose.pose, msg.twist.twist
            row.update(position=(ps.position.x, ps.position.y, ps.position.z),
                       orientation=(ps.orientation.x, ps.orientation.y, ps.orientation.z,
                                    ps.orientation.w),
                       linear=(tw.linear.x, tw.linear.y, tw.linear.z),
                       angular=(tw.angular.x, tw.angular.y, tw.angular.z))
        else:
            row.update(position=tuple(msg.position), velocity=tuple(msg.velocity),
                       effort=tuple(msg.effort))
            cols.setdefault('name', [list(msg.name)])
        for k, v in row.items():
            if k != 'name':
                cols.setdefault(k, []).append(v)
    del dec
    out: dict[str, Any] = {'log_time': np.asarray(logs, dtype=np.int64)}
    for k, v in cols.items():
        out[k] = v[0] if k == 'name' else np.asarray(v)
    if 'name' in out:
        out['name'] = list(out['name'])
    return out


#: Message types with a vectorised decoder.
FAST_TYPES = tuple(_FAST)


def decode_block(msg_type: str, raw: bytes, offsets: np.ndarray, topic: str = ''
                 ) -> dict[str, Any]:
    """Decode the messages at record ``offsets`` of one block (``BagReader.iter_blocks``).

    Returns the type's arrays (see the module doc) plus ``frame_id`` (of the first
    message) or, for JointState, ``name``. Raises :class:`NotPlainCDR` if a payload is
    not plain little-endian CDR, BagError for a type without a fast decoder.
    """
    fn = _FAST.get(msg_type)
    if fn is None:
        raise BagError(f'no fast decoder for {topic} ({msg_type}); fast types: '
                       f'{", ".join(_FAST)}; use BagReader.decoded_messages instead')
    buf = np.frombuffer(raw, dtype=np.uint8)
    body, end = _payload_positions(buf, offsets)
    return _finish(fn(buf, body, end), raw, buf, body, topic)


def _finish(block: dict, raw: bytes, buf: np.ndarray, body: np.ndarray, topic: str) -> dict:
    if '_names' in block:
        block['name'] = _check_names(raw, buf, *block.pop('_names'), topic)
    else:
        block['frame_id'] = _read_str(raw, int(body[0]) + 8) if len(body) else ''
    return block


def decode_payloads(msg_type: str, payloads: list[bytes], topic: str = '') -> dict[str, Any]:
    """Decode CDR payloads as a node takes them (``raw=True``) with the fast decoders.

    The same arrays as :func:`decode_block` for a list of whole payloads (4-byte
    encapsulation header first), e.g. the samples a polled subscription took. Raises
    :class:`NotPlainCDR` if one is not plain little-endian CDR (a peer of another DDS
    vendor may send XCDR2), BagError if one is shorter than its type's layout.
    """
    fn = _FAST.get(msg_type)
    if fn is None:
        raise BagError(f'no fast decoder for {topic} ({msg_type}); fast types: '
                       f'{", ".join(_FAST)}')
    raw = b''.join(payloads)
    buf = np.frombuffer(raw, dtype=np.uint8)
    sizes = np.fromiter((len(b) for b in payloads), dtype=np.int64, count=len(payloads))
    start = np.zeros(len(payloads), dtype=np.int64)
    np.cumsum(sizes[:-1], out=start[1:])
    if np.any(sizes < 12):
        raise BagError(f'{topic or msg_type}: a payload of {int(sizes.min())} bytes is '
                       'shorter than its layout')
    enc = buf[start[:, None] + np.arange(2)].view('<u2').reshape(-1)
    if np.any(enc != _CDR_LE):
        raise NotPlainCDR()
    body = start + 4
    return _finish(fn(buf, body, start + sizes), raw, buf, body, topic)


def iter_topic_blocks(reader: BagReader, topic: str):
    """Yield one dict of arrays per chunk of a hot-type topic (in file order)."""
    typ = reader.topic_type(topic)
    if typ not in _FAST:
        raise BagError(f'{reader.path}: no fast decoder for {topic} ({typ}); fast types: '
                       f'{", ".join(_FAST)}; use BagReader.decoded_messages instead')
    for raw, index in reader.iter_blocks(topic):
        times, offsets = index[topic]
        block = decode_block(typ, raw, offsets, topic)
        block['log_time'] = times
        yield block


def _names_at(raw: bytes, pos: int, body: int) -> list[str]:
    """Decode the string sequence whose count is at ``pos`` (alignment relative to body)."""
    n = int.from_bytes(raw[pos:pos + 4], 'little')
    pos += 4
    out = []
    for _ in range(n):
        pos += (-(pos - body)) % 4
        out.append(_read_str(raw, pos))
        pos += 4 + int.from_bytes(raw[pos:pos + 4], 'little')
    return out


def _check_names(raw: bytes, buf: np.ndarray, start: np.ndarray, end: np.ndarray,
                 body: np.ndarray, topic: str) -> list[str]:
    """Return the joint names, checking every message of the block has the same ones."""
    if not len(start):
        return []
    names = _names_at(raw, int(start[0]), int(body[0]))
    size = int(end[0] - start[0])
    if np.all(end - start == size):
        region = buf[start[:, None] + np.arange(size)]
        if np.all(region == region[0]):
            return names
    for s, b in zip(start, body):
        if _names_at(raw, int(s), int(b)) != names:
            raise BagError(f'{topic}: JointState names change within the topic; '
                           f'use BagReader.decoded_messages')
    return names


def read_topic(reader: BagReader, topic: str) -> dict[str, Any]:
    """Decode a whole hot-type topic into arrays sorted by log time (see module doc)."""
    typ = reader.topic_type(topic)
    expected = reader.topics()[topic][1]
    out: dict[str, Any] = {}
    n = 0
    try:
        # Fill preallocated arrays block by block: memory is the result plus one chunk.
        for block in iter_topic_blocks(reader, topic):
            m = len(block['log_time'])
            if not out:
                for key, val in block.items():
                    if isinstance(val, np.ndarray):
                        out[key] = np.empty((max(expected, m),) + val.shape[1:], val.dtype)
                    else:
                        out[key] = val
            if n + m > len(out['log_time']):  # more than the summary counted
                for key, val in out.items():
                    if isinstance(val, np.ndarray):
                        grown = np.empty((max(2 * len(val), n + m),) + val.shape[1:], val.dtype)
                        grown[:n] = val[:n]
                        out[key] = grown
            for key, val in block.items():
                if isinstance(val, np.ndarray):
                    out[key][n:n + m] = val
            n += m
    except NotPlainCDR:
        return _generic_rows(reader, topic, typ)
    if not out:
        return {'log_time': np.zeros(0, dtype=np.int64), 'stamp': np.zeros(0, dtype=np.int64)}
    for key, val in out.items():
        if isinstance(val, np.ndarray) and len(val) != n:
            out[key] = val[:n]
    if np.any(np.diff(out['log_time']) < 0):
        order = np.argsort(out['log_time'], kind='stable')
        for key, val in out.items():
            if isinstance(val, np.ndarray):
                out[key] = val[order]
    return out


def read_wrench(reader: BagReader, topic: str) -> dict[str, Any]:
    """Read a WrenchStamped topic: log_time, stamp, force (N,3), torque (N,3), frame_id."""
    _expect(reader, topic, 'geometry_msgs/msg/WrenchStamped')
    return read_topic(reader, topic)


def read_odometry(reader: BagReader, topic: str) -> dict[str, Any]:
    """Read an Odometry topic: log_time, stamp, position, orientation, linear, angular."""
    _expect(reader, topic, 'nav_msgs/msg/Odometry')
    return read_topic(reader, topic)


def read_joint_state(reader: BagReader, topic: str) -> dict[str, Any]:
    """Read a JointState topic: log_time, stamp, name, position/velocity/effort (N,J)."""
    _expect(reader, topic, 'sensor_msgs/msg/JointState')
    return read_topic(reader, topic)


def _expect(reader: BagReader, topic: str, typ: str) -> None:
    have = reader.topic_type(topic)
    if have != typ:
        raise BagError(f'{reader.path}: topic {topic} is {have}, not {typ}')
