"""The loop's per-step messages as serialized bytes, written and read in place.

rclpy converts every published Python message into its C struct and every taken sample
into a new Python object (for a JointState: lists of str, arrays, nested headers). In
lockstep the loop's two nodes spend about half their busy time in those conversions
(py-spy, README ``bench_lockstep``), for messages whose layout never changes during a run
and of which each step reads or writes a stamp and a few float64 values.

- ``Template``: one message serialized once by rclpy (``serialize_message``, so the
  bytes are what rclpy would send, up to alignment padding), into which each step
  writes its stamp and float64 fields by offset; ``Publisher.publish(bytes)`` sends
  them as they are (rmw ``publish_serialized_message``). The offsets are found by
  serializing the message with marker values, and the template proves itself against
  rclpy when built: a message it cannot reproduce field for field is refused
  (``NotPlainCDR``) and the node publishes Python messages as before.
- ``wrench_force`` and ``joint_entry`` read the fields the loop needs from a raw sample
  (plain CDR, little endian: the encapsulation rmw_fastrtps and rmw_cyclonedds write for
  ROS 2 messages; layout from the ROS 2 message definitions). Anything else, e.g.
  another vendor's XCDR2, raises ``NotPlainCDR`` and the caller deserializes the sample
  with rclpy.
"""

from __future__ import annotations

import struct
from typing import Callable, Sequence

from rclpy.serialization import deserialize_message, serialize_message

from panto_ros.bag.decode import NotPlainCDR
from panto_ros.nodes.common import set_stamp

PLAIN_CDR_LE = b'\x00\x01'
_STAMP = struct.Struct('<iI')
_F64 = struct.Struct('<d')
_U32 = struct.Struct('<I')
_MARK_SEC, _MARK_NSEC = 0x1A2B3C4D, 0x2BCDEF01  # an improbable stamp (1983, 0.734 s)


def header_stamp(msg):
    """Return a stamped message's ``header.stamp`` (the Writers' ``stamp``)."""
    return msg.header.stamp


def _marks(n: int) -> list[float]:
    # Improbable finite values whose 8 bytes are all different from each other.
    return [-987654.3210123457 - 1.0312 * i for i in range(n)]


class Template:
    """A message's serialized bytes with a stamp and ``n`` float64 fields to fill.

    ``stamp(msg)`` returns the message's ``builtin_interfaces/Time`` to write;
    ``put(msg, values)`` writes ``n`` floats into the message (the order of
    ``fill``'s values). Fields are located by serializing with marker values.
    """

    def __init__(self, msg, stamp: Callable, put: Callable[[object, Sequence[float]], None],
                 n: int):
        self._msg, self._stamp, self._put = msg, stamp, put
        self._buf = bytearray(self._serialize(_MARK_SEC, _MARK_NSEC, _marks(n)))
        if self._buf[:2] != PLAIN_CDR_LE:
            raise NotPlainCDR(f'{type(msg).__name__}: encapsulation {bytes(self._buf[:2])!r}')
        self._at_stamp = self._find(_STAMP.pack(_MARK_SEC, _MARK_NSEC), 'stamp')
        self._at = [self._find(_F64.pack(v), f'field {i}') for i, v in enumerate(_marks(n))]
        # Check against rclpy with other values, so a field written twice or a wrong
        # offset cannot pass. The messages are compared, not the bytes: Fast CDR leaves
        # alignment padding as it finds it in its buffer.
        check = [1.5 + 0.25 * i for i in range(n)]
        got = deserialize_message(self.fill(123_456_789_012, *check), type(msg))
        self._serialize(123, 456_789_012, check)
        if got != msg:
            raise NotPlainCDR(f'{type(msg).__name__}: the template does not reproduce rclpy')

    def _serialize(self, sec: int, nsec: int, values: Sequence[float]) -> bytes:
        t = self._stamp(self._msg)
        t.sec, t.nanosec = sec, nsec
        self._put(self._msg, values)
        return serialize_message(self._msg)

    def _find(self, pattern: bytes, what: str) -> int:
        at = self._buf.find(pattern)
        if at < 0 or self._buf.find(pattern, at + 1) >= 0:
            raise NotPlainCDR(f'{type(self._msg).__name__}: {what} not found once')
        return at

    def fill(self, t_ns: int, *values: float) -> bytes:
        """Return the message stamped ``t_ns`` (>= 0) with ``values``, serialized."""
        buf = self._buf
        _STAMP.pack_into(buf, self._at_stamp, t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        for at, v in zip(self._at, values):
            _F64.pack_into(buf, at, v)
        return bytes(buf)


def _stamp_ns(data: bytes) -> int:
    sec, nsec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def _skip_string(data: bytes, pos: int) -> int:
    """Return the body offset after the CDR string at body offset ``pos``."""
    pos += -pos % 4
    (n,) = _U32.unpack_from(data, 4 + pos)
    if n == 0 or 4 + pos + 4 + n > len(data):
        raise NotPlainCDR('string runs past the sample')
    return pos + 4 + n


def _check(data: bytes) -> None:
    if data[:2] != PLAIN_CDR_LE:
        raise NotPlainCDR(f'encapsulation {bytes(data[:2])!r}')


def wrench_force(data: bytes) -> tuple[int, float]:
    """Return (stamp ns, wrench.force.z) of a serialized geometry_msgs/WrenchStamped."""
    try:
        _check(data)
        pos = _skip_string(data, 8)  # body: stamp 0-8, frame_id from 8
        pos += -pos % 8
        return _stamp_ns(data), _F64.unpack_from(data, 4 + pos + 16)[0]
    except struct.error as exc:
        raise NotPlainCDR(f'WrenchStamped: {exc}') from None


def joint_entry(data: bytes, name: str) -> tuple[int, float, float] | None:
    """Return (stamp ns, position, velocity) of joint ``name`` in a sensor_msgs/JointState.

    None when the joint is missing or has no position or velocity.
    """
    try:
        _check(data)
        pos = _skip_string(data, 8)
        pos += -pos % 4
        (count,) = _U32.unpack_from(data, 4 + pos)
        pos += 4
        want, index = name.encode() + b'\x00', None
        for i in range(count):
            pos += -pos % 4
            (n,) = _U32.unpack_from(data, 4 + pos)
            if index is None and data[8 + pos:8 + pos + n] == want:
                index = i
            pos += 4 + n
        values = []
        for _ in range(2):  # position, then velocity
            pos += -pos % 4
            (k,) = _U32.unpack_from(data, 4 + pos)
            pos += 4
            if k:
                pos += -pos % 8
            if index is None or index >= k:
                return None
            values.append(_F64.unpack_from(data, 4 + pos + 8 * index)[0])
            pos += 8 * k
        return _stamp_ns(data), values[0], values[1]
    except struct.error as exc:
        raise NotPlainCDR(f'JointState: {exc}') from None


def decode_or_deserialize(data: bytes, msg_type, fast: Callable, slow: Callable):
    """``fast(data)``; for a sample it cannot read, ``slow(deserialize_message(...))``.

    None when rclpy cannot deserialize the sample either (a malformed foreign sample:
    the caller counts it as a bad one).
    """
    try:
        return fast(data)
    except NotPlainCDR:
        try:
            msg = deserialize_message(data, msg_type)
        except Exception:  # noqa: BLE001 - rclpy raises whatever its C layer reports
            return None
        return slow(msg)


class Writer:
    """A publisher of one stream whose steps change a stamp and ``n`` float64 fields.

    Publishes ``Template`` bytes; when the template cannot be built (``NotPlainCDR``)
    it writes the fields into ``msg`` and publishes the message, as rclpy nodes do.
    """

    def __init__(self, pub, msg, stamp: Callable, put: Callable[[object, Sequence[float]],
                                                                 None], n: int):
        self._pub, self._msg, self._stamp, self._put = pub, msg, stamp, put
        try:
            self.template: Template | None = Template(msg, stamp, put, n)
        except NotPlainCDR:
            self.template = None

    def publish(self, t_ns: int, *values: float) -> None:
        """Publish the stream's message stamped ``t_ns`` with ``values``."""
        if self.template is not None:
            self._pub.publish(self.template.fill(t_ns, *values))
            return
        set_stamp(self._stamp(self._msg), t_ns)
        self._put(self._msg, values)
        self._pub.publish(self._msg)
