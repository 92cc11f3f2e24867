"""Reading the analysis topics of a bag in one streaming pass (panto_ros.bag underneath).

One pass over the bag's chunks serves every wanted topic: each chunk is read and
decompressed once and each topic's messages in it are decoded with the bag library's
vectorised decoders (WrenchStamped, Odometry, JointState) into numpy arrays. Bags whose
payloads are not plain little-endian CDR fall back to the library's generic decoder,
still streaming, in batches.

Times: ``header.stamp`` (simulated time in panto_ros bags) in seconds; a topic whose
stamps are all zero (a recorder that does not stamp) uses the log time instead.
"""

from __future__ import annotations

import json
from typing import Any, Iterator
import warnings

import numpy as np

from panto_ros.bag import BagCorruptionWarning, BagError, BagReader, BagRecoveryWarning, decode

WRENCH = 'geometry_msgs/msg/WrenchStamped'
ODOMETRY = 'nav_msgs/msg/Odometry'
JOINT_STATE = 'sensor_msgs/msg/JointState'
STRING = 'std_msgs/msg/String'
HEAD_JOINTS = ('panhead', 'head')
GENERIC_BATCH = 20000


def open_bag(path) -> tuple[BagReader, list[str]]:
    """Open a bag; return the reader and the recovery warnings it raised.

    Damage (CRC and framing failures) is not among the notes: it is in ``reader.damage``,
    which also collects the damaged chunks found later, as they are read.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', BagRecoveryWarning)
        reader = BagReader(path)
    notes = [str(w.message) for w in caught if issubclass(w.category, BagRecoveryWarning)
             and not issubclass(w.category, BagCorruptionWarning)]
    return reader, notes


def integrity(reader: BagReader, force_topic: str | None = None) -> dict[str, Any]:
    """Return what the CRC and framing checks found: damaged regions and messages lost."""
    damage = reader.damage
    lost = reader.messages_lost
    force_lost: int | None = 0
    for d in damage:
        if d.lost is None:
            force_lost = None
        elif force_lost is not None and force_topic:
            force_lost += d.lost.get(force_topic, 0)
    return {'intact': not damage, 'damaged_regions': [d.as_dict() for d in damage],
            'damaged_chunks': sum(1 for d in damage if d.region == 'chunk'),
            'messages_lost': lost, 'force_messages_lost': force_lost,
            'notes': [str(d) for d in damage]}


def geometry_run_ids(reader: BagReader, topic: str) -> tuple[int, list[str]]:
    """Return (number of line-geometry messages, distinct ``run_id`` values they carry)."""
    found = resolve_topic(reader, topic)
    if found is None or reader.topics()[found][0] != STRING:
        return 0, []
    count = reader.topics()[found][1]
    if count <= 1:
        geo = line_geometry(reader, found)
        rid = geo.get('run_id') if geo else None
        return count, [str(rid)] if rid is not None else []
    ids: list[str] = []
    dec = reader.decoder(found)
    for _, _, _, data in reader.messages([found]):
        try:
            geo = json.loads(dec(data).data)
        except ValueError:
            continue
        rid = geo.get('run_id') if isinstance(geo, dict) else None
        if rid is not None and str(rid) not in ids:
            ids.append(str(rid))
    return count, ids


def rig_statuses(reader: BagReader, topic: str = 'rig/status') -> list[dict]:
    """Return rig_bridge's ``rig/status`` JSON objects in recorded order ([] if none).

    The latched status changes with the phase, a trip and the exit: a few messages a
    run, whatever its length. A message that is not a JSON object is skipped.
    """
    found = resolve_topic(reader, topic)
    if found is None or reader.topics()[found][0] != STRING:
        return []
    dec = reader.decoder(found)
    out = []
    for _, _, _, data in reader.messages([found]):
        try:
            st = json.loads(dec(data).data)
        except ValueError:
            continue
        if isinstance(st, dict):
            out.append(st)
    return out


def topic_listing(reader: BagReader) -> str:
    """Return 'topic (type, n msgs), ...' of every topic in the bag."""
    items = sorted(reader.topics().items())
    return ', '.join(f'{n} ({t}, {c} msgs)' for n, (t, c) in items) or 'no topics'


def resolve_topic(reader: BagReader, topic: str) -> str | None:
    """Find ``topic`` as recorded; None if there is no single match.

    Exact, with or without the leading slash that ``ros2 bag record`` writes, or the one
    topic ending in ``/<topic>`` (a node namespace).
    """
    topics = reader.topics()
    bare = topic.lstrip('/')
    for cand in (topic, '/' + bare, bare):
        if cand in topics:
            return cand
    tail = [n for n in topics if n.endswith('/' + bare)]
    return tail[0] if len(tail) == 1 else None


def require(reader: BagReader, topic: str, typ: str, hint: str = '') -> str:
    """Return the recorded name of ``topic``.

    BagError listing the bag's topics if it is missing or of another type.
    """
    topics = reader.topics()
    found = resolve_topic(reader, topic)
    if found is None:
        raise BagError(f'{reader.path}: no topic {topic!r}{hint}; the bag has: '
                       f'{topic_listing(reader)}')
    topic = found
    if topics[topic][0] != typ:
        raise BagError(f'{reader.path}: topic {topic!r} is {topics[topic][0]}, not {typ}; '
                       f'the bag has: {topic_listing(reader)}')
    return topic


def line_geometry(reader: BagReader, topic: str) -> dict | None:
    """Return the latched line-geometry JSON (its first message), or None if absent.

    Only the chunks up to the first one holding the topic are read (a latched topic is
    recorded at the start), so this costs one chunk, not a pass over the bag.
    """
    topics = reader.topics()
    topic = resolve_topic(reader, topic)
    if topic is None or topics[topic][0] != STRING:
        return None
    first = reader.first_message(topic)
    text = reader.decoder(topic)(first[1]).data if first is not None else None
    if text is None:
        return None
    try:
        geo = json.loads(text)
    except ValueError:
        return None
    return geo if isinstance(geo, dict) else None


def head_index(names: list[str], n_joints: int) -> int:
    """Panhead joint: the one named panhead/head, else the last joint."""
    for want in HEAD_JOINTS:
        if want in names:
            return names.index(want)
    return n_joints - 1


def _fast_block(typ: str, raw: bytes, times, offsets, topic: str):
    # The bag library's per-chunk decoder; iter_topic_blocks() wraps the same call but
    # reads the file once per topic, and this pass serves all topics at once.
    block = decode.decode_block(typ, raw, offsets, topic)
    block['log_time'] = times
    return block


def _columns(typ: str, block: dict, head: int | None) -> dict[str, np.ndarray]:
    """Reduce a decoded block to the columns the analysis uses."""
    stamp = np.asarray(block['stamp'], dtype=np.int64)
    out = {'stamp': stamp, 'log_time': np.asarray(block['log_time'], dtype=np.int64),
           'frame_id': block.get('frame_id', '')}
    if typ == WRENCH:
        out['value'] = np.asarray(block['force'])[:, 2].astype(float)
    elif typ == ODOMETRY:
        out['x'] = np.asarray(block['position'])[:, 0].astype(float)
        out['v'] = np.asarray(block['linear'])[:, 0].astype(float)
    else:
        pos = np.asarray(block['position'], dtype=float)
        if pos.ndim != 2 or pos.shape[1] == 0:
            out['value'] = np.full(stamp.size, np.nan)
        else:
            k = head_index(list(block.get('name') or []), pos.shape[1]) if head is None \
                else head
            out['value'] = pos[:, k]
    return out


def iter_topics(reader: BagReader, topics: dict[str, str]
                ) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    """Yield (topic, columns) per chunk and topic, for ``topics`` = {name: type}.

    Columns: ``stamp`` and ``log_time`` (int64 ns) and ``value`` (force.z, or the
    panhead joint position) or ``x`` and ``v`` (odometry).
    """
    names = list(topics)
    first = True
    try:
        for raw, index in reader.iter_blocks(names):
            decoded = []
            for topic, (times, offsets) in index.items():
                typ = topics[topic]
                decoded.append((topic, _columns(typ, _fast_block(
                    typ, raw, times, offsets, topic), None)))
            first = False
            yield from decoded
    except decode.NotPlainCDR:
        if not first:
            raise BagError(f'{reader.path}: payload encodings change within the bag') from None
        yield from _iter_generic(reader, topics)


def _iter_generic(reader: BagReader, topics: dict[str, str]):
    """Slow path: the generic decoder, batched per topic (still streaming)."""
    rows: dict[str, list] = {t: [] for t in topics}

    def flush(topic):
        typ = topics[topic]
        batch = rows[topic]
        rows[topic] = []
        stamp = np.array([r[0] for r in batch], dtype=np.int64)
        log = np.array([r[1] for r in batch], dtype=np.int64)
        cols = {'stamp': stamp, 'log_time': log}
        if typ == ODOMETRY:
            cols['x'] = np.array([r[2] for r in batch], dtype=float)
            cols['v'] = np.array([r[3] for r in batch], dtype=float)
        else:
            cols['value'] = np.array([r[2] for r in batch], dtype=float)
        return topic, cols

    for topic, log, msg in reader.decoded_messages(list(topics)):
        typ = topics[topic]
        st = msg.header.stamp
        stamp = int(st.sec) * 1_000_000_000 + int(st.nanosec)
        if typ == WRENCH:
            rows[topic].append((stamp, log, float(msg.wrench.force.z)))
        elif typ == ODOMETRY:
            rows[topic].append((stamp, log, float(msg.pose.pose.position.x),
                                float(msg.twist.twist.linear.x)))
        else:
            pos = list(msg.position)
            k = head_index(list(msg.name), len(pos))
            rows[topic].append((stamp, log, float(pos[k]) if pos else float('nan')))
        if len(rows[topic]) >= GENERIC_BATCH:
            yield flush(topic)
    for topic in topics:
        if rows[topic]:
            yield flush(topic)


class Clock:
    """Chooses per topic between header stamps and log times.

    Header stamps, unless every stamp is zero (a publisher that does not stamp). A
    loop's t0 samples are stamped 0 and re-sent during the handshake, and with several
    pantographs they can fill a topic's first chunk alone, so blocks whose stamps are all
    zero are held (up to ``UNDECIDED_LIMIT`` samples) until a nonzero stamp decides.
    """

    #: Samples of zero stamps after which a topic is taken as unstamped (10 s at 1 kHz).
    UNDECIDED_LIMIT = 10_000

    def __init__(self):
        self.use_log: dict[str, bool] = {}
        self._held: dict[str, list[dict[str, np.ndarray]]] = {}

    def feed(self, topic: str, cols: dict[str, np.ndarray]) -> list[tuple[np.ndarray, dict]]:
        """Return the (seconds, block) pairs of ``topic`` that can be used now, in order."""
        if topic in self.use_log:
            return [(self._seconds(topic, cols), cols)]
        held = self._held.setdefault(topic, [])
        held.append(cols)
        if np.any(cols['stamp']):
            self.use_log[topic] = False
        elif sum(c['stamp'].size for c in held) >= self.UNDECIDED_LIMIT:
            self.use_log[topic] = True
        else:
            return []
        del self._held[topic]
        return [(self._seconds(topic, c), c) for c in held]

    def flush(self) -> list[tuple[str, np.ndarray, dict]]:
        """Return the blocks still held at the end: their topics never had a stamp."""
        out = []
        for topic, held in self._held.items():
            self.use_log[topic] = any(c['stamp'].size for c in held)
            out += [(topic, self._seconds(topic, c), c) for c in held]
        self._held = {}
        return out

    def _seconds(self, topic: str, cols: dict[str, np.ndarray]) -> np.ndarray:
        ns = cols['log_time'] if self.use_log[topic] else cols['stamp']
        return ns.astype(np.float64) * 1e-9

    def describe(self) -> dict[str, str]:
        """Return the time source of each topic."""
        return {t: ('log time (header stamps are zero)' if v else 'header.stamp')
                for t, v in self.use_log.items()}


def summary(reader: BagReader) -> dict[str, Any]:
    """Return the bag's topics as {topic: {type, count}}."""
    return {n: {'type': t, 'count': c} for n, (t, c) in sorted(reader.topics().items())}
