"""Vectorised CDR serialisation of the panto_ros stream types, for writing large bags.

Builds the payloads of many messages at once with numpy (fixed layout per topic), in
the byte layout rclpy/Fast DDS produce (XCDR1 little endian: 4-byte encapsulation
header ``00 01 00 00``, alignment relative to the byte after it; see the ROS 2 message
definitions). Used to turn a batch simulation into a panto_ros-style bag (tests,
benchmarks) through the project's :class:`panto_ros.bag.BagWriter`. Padding bytes are
zero (rclpy leaves them undefined); tests read the payloads back with
``rclpy.serialization.deserialize_message``.
"""

from __future__ import annotations

import json

import numpy as np

ENCAPSULATION = b'\x00\x01\x00\x00'


def _pad(n: int, k: int) -> int:
    return (-n) % k


def _string(text: str, pos: int) -> tuple[bytes, int]:
    """CDR string at body offset ``pos`` (4-aligned first); return bytes and new pos."""
    pad = _pad(pos, 4)
    raw = text.encode('utf-8') + b'\x00'
    out = b'\x00' * pad + len(raw).to_bytes(4, 'little') + raw
    return out, pos + len(out)


def _header(frame_id: str) -> tuple[bytes, int, int]:
    """Stamp placeholder + frame_id; return (bytes, stamp offset, end offset)."""
    frame, pos = _string(frame_id, 8)
    return b'\x00' * 8 + frame, 0, pos


def _fill(template: bytes, n: int) -> np.ndarray:
    return np.tile(np.frombuffer(template, dtype=np.uint8), (n, 1))


def _put(rows: np.ndarray, offset: int, values: np.ndarray, dtype: str) -> None:
    vals = np.ascontiguousarray(values, dtype=dtype)
    size = np.dtype(dtype).itemsize
    rows[:, offset:offset + size] = vals.view(np.uint8).reshape(-1, size)


def _stamps(rows: np.ndarray, offset: int, stamp_ns: np.ndarray) -> None:
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    _put(rows, offset, stamp_ns // 1_000_000_000, '<i4')
    _put(rows, offset + 4, stamp_ns % 1_000_000_000, '<u4')


def wrench_stamped(stamp_ns, force_z, frame_id: str = 'panhead') -> np.ndarray:
    """Payloads (n, size) uint8 of geometry_msgs/WrenchStamped with force.z set."""
    head, st, pos = _header(frame_id)
    pad = _pad(pos, 8)
    body = head + b'\x00' * pad + b'\x00' * 48
    rows = _fill(ENCAPSULATION + body, len(force_z))
    _stamps(rows, 4 + st, stamp_ns)
    _put(rows, 4 + pos + pad + 16, force_z, '<f8')
    return rows


def odometry(stamp_ns, x, v, frame_id: str = 'track', child_frame_id: str = 'train'
             ) -> np.ndarray:
    """Payloads of nav_msgs/Odometry: pose.position.x = x, twist.linear.x = v, w = 1."""
    head, st, pos = _header(frame_id)
    child, pos = _string(child_frame_id, pos)
    pad = _pad(pos, 8)
    start = pos + pad
    n_doubles = 7 + 36 + 6 + 36
    body = head + child + b'\x00' * pad + b'\x00' * (8 * n_doubles)
    rows = _fill(ENCAPSULATION + body, len(x))
    _stamps(rows, 4 + st, stamp_ns)
    _put(rows, 4 + start, x, '<f8')
    _put(rows, 4 + start + 8 * 6, np.ones(len(x)), '<f8')  # orientation.w
    _put(rows, 4 + start + 8 * (7 + 36), v, '<f8')
    return rows


def joint_state(stamp_ns, names: list[str], position: np.ndarray,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None,
                frame_id: str = '') -> np.ndarray:
    """Payloads of sensor_msgs/JointState; arrays (n, joints)."""
    position = np.asarray(position, dtype=float).reshape(len(stamp_ns), -1)
    n, j = position.shape
    head, st, pos = _header(frame_id)
    parts = [head]
    pad = _pad(pos, 4)
    parts.append(b'\x00' * pad + len(names).to_bytes(4, 'little'))
    pos += pad + 4
    for name in names:
        s, pos = _string(name, pos)
        parts.append(s)
    offsets = []
    arrays = [position, velocity, effort]
    for arr in arrays:
        count = 0 if arr is None else np.asarray(arr).reshape(n, -1).shape[1]
        pad = _pad(pos, 4)
        parts.append(b'\x00' * pad + count.to_bytes(4, 'little'))
        pos += pad + 4
        if count:
            pad = _pad(pos, 8)
            parts.append(b'\x00' * pad)
            pos += pad
            offsets.append((pos, count))
            parts.append(b'\x00' * (8 * count))
            pos += 8 * count
        else:
            offsets.append((pos, 0))
    rows = _fill(ENCAPSULATION + b''.join(parts), n)
    _stamps(rows, 4 + st, stamp_ns)
    for (off, count), arr in zip(offsets, arrays):
        if count:
            a = np.asarray(arr, dtype=float).reshape(n, count)
            for k in range(count):
                _put(rows, 4 + off + 8 * k, a[:, k], '<f8')
    return rows


def string(text: str) -> bytes:
    """Payload of std_msgs/String."""
    s, _ = _string(text, 0)
    return ENCAPSULATION + s


def write_simulation_bag(folder, result, *, geometry: dict | None = None,
                         with_head: bool = True, with_wire: bool = False,
                         head_names: tuple[str, ...] = ('frame', 'panhead'),
                         overwrite: bool = False, compression: str = 'zstd',
                         block: int = 100_000, extra_topics: bool = True) -> None:
    """Write a batch :class:`~panto_ros.physics.simulation.SimulationResult` as a bag.

    Topics as the panto_ros nodes name them: ``contact_force``, ``train/odometry``,
    ``panhead/state`` (the last joint is the panhead), optionally ``wire/excitation``
    and ``line/geometry`` (JSON). Header stamps are the simulated times; log times too.
    """
    from panto_ros.bag import BagWriter
    n = result.time.size
    stamp = np.round(result.time * 1e9).astype(np.int64)
    with BagWriter(folder, overwrite=overwrite, compression=compression) as w:
        if geometry is not None:
            w.add_topic('line/geometry', 'std_msgs/msg/String')
            w.write('line/geometry', string(json.dumps(geometry)), 0)
        w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('train/odometry', 'nav_msgs/msg/Odometry')
        if with_head:
            w.add_topic('panhead/state', 'sensor_msgs/msg/JointState')
        if with_wire:
            w.add_topic('wire/excitation', 'sensor_msgs/msg/JointState')
        speed = np.full(n, result.speed)
        for a in range(0, n, block):
            b = min(n, a + block)
            st = stamp[a:b]
            streams = [('contact_force', wrench_stamped(st, result.force[a:b])),
                       ('train/odometry', odometry(st, result.position[a:b], speed[a:b]))]
            if with_head:
                zf = result.head_z[a:b] * 0.0 if result.states is None else \
                    result.states[a:b, 0]
                streams.append(('panhead/state', joint_state(
                    st, list(head_names), np.column_stack([zf, result.head_z[a:b]]))))
            if with_wire:
                streams.append(('wire/excitation', joint_state(
                    st, ['contact_wire'], result.wire_z[a:b], result.wire_v[a:b],
                    result.force[a:b])))
            for i in range(b - a):
                t = int(st[i])
                for topic, rows in streams:
                    w.write(topic, rows[i].tobytes(), t)
