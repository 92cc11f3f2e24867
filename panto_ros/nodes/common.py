"""What the panto_ros nodes share: the topic contract's QoS, stamps, diagnostics, main.

The topics (relative names, so a namespace or a remap moves them), their messages and
units, the simulated time of the stamps and the QoS of each stream are described in
docs/hil_protocol.md. In short: the high-rate streams are best effort (sensor data) in
realtime and reliable keep-last 10000 in lockstep, so both ends read their ``mode``;
commands are reliable; the line geometry is latched. ``run_node`` is the one main of
every node (signals, executor, clean shutdown); ``take_pending`` the safety net for a
lost executor wake-up.

The rig hardware side (rig_bridge <-> a ros2_control rig or virtual_rig: rig/load_cell,
rig/actuator/state and command, rig/segment/imu, rig/status, rig/estop) is described in
docs/hil_protocol.md, "The rig hardware side".
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from typing import Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions

from panto_ros.nodes.params import MODES, parse_wait_for  # noqa: F401 (re-exported)
from panto_ros.physics.params import ConfigError

WIRE_JOINT = 'contact_wire'
#: On a line with overlaps (two contact wires), wire/excitation also carries each wire
#: slot under these names (NaN where that wire is absent); WIRE_JOINT is the lower one.
WIRE_SLOT_JOINTS = ('contact_wire_1', 'contact_wire_2')
#: Joint name of the rig's wire-segment actuator (rig hardware side, see rig_bridge).
RIG_JOINT = 'wire_segment'
#: Suffix of the command echo's joint in rig/actuator/state (:func:`echo_joint`).
ECHO_SUFFIX = '/command'


def echo_joint(joint: str) -> str:
    """Return the name of ``joint``'s command echo in rig/actuator/state."""
    return joint + ECHO_SUFFIX

#: Reliable keep-last queue for the streams in lockstep. The loop itself has one sample
#: in flight, but listeners outside it (monitor, recorder, tools) may fall behind the
#: loop for a while: the depth lets one lag 10 s at 1 kHz without a loss. (KEEP_ALL
#: would throttle the loop instead, but a writer whose history fills then fails its
#: publish after max_blocking_time, which would stop the simulation.)
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)


#: A listener's side of the realtime streams: best effort like the publisher (so they
#: match) but a deep queue, so a monitor busy for a few ms loses nothing (the depth of a
#: best-effort reader only bounds what it buffers before the callback takes it).
LISTENER_REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                   reliability=ReliabilityPolicy.BEST_EFFORT,
                                   durability=DurabilityPolicy.VOLATILE)


#: The loop's own readers in realtime (the catenary's contact_force, pantograph_sim's
#: wire/excitation): best effort like the writers, but a history that holds the largest
#: backlog the loop survives. pantograph_sim drops a backlog of more than
#: ``max_lag_ticks`` (100) as a slip; anything less is a burst of samples its peer must
#: take in order. The sensor-data depth of 5 overflowed at every stall of the reader's
#: thread longer than 5 ms (7-22 steps bridged at the start of every run, measured).
LOOP_READER_REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                      reliability=ReliabilityPolicy.BEST_EFFORT,
                                      durability=DurabilityPolicy.VOLATILE)


def loop_reader_qos(mode: str) -> QoSProfile:
    """QoS of a reader inside the loop (catenary, pantograph_sim) in ``mode``."""
    return LOOP_READER_REALTIME_QOS if mode == 'realtime' else stream_qos(mode)


def listener_qos(mode: str) -> QoSProfile:
    """QoS of a subscription outside the loop (monitor, tools) in ``mode``."""
    return LISTENER_REALTIME_QOS if mode == 'realtime' else stream_qos(mode)


def stream_qos(mode: str) -> QoSProfile:
    """QoS of the high-rate streams in ``mode`` (the same on both ends)."""
    if mode == 'lockstep':
        return LOCKSTEP_QOS
    if mode == 'realtime':
        return qos_profile_sensor_data
    raise ValueError(f'unknown mode {mode!r}; known: {", ".join(MODES)}')


# --- time -------------------------------------------------------------------------------

def step_ns(n: int, rate_hz: float) -> int:
    """Return the simulated time of step ``n`` in integer nanoseconds."""
    return int(round(n * 1e9 / rate_hz))


def step_of(t_ns: int, rate_hz: float) -> int:
    """Return the step number of a stamp in nanoseconds (the nearest step)."""
    return int(round(t_ns * rate_hz / 1e9))


def to_stamp(t_ns: int) -> Time:
    """builtin_interfaces/Time from nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def set_stamp(stamp: Time, t_ns: int) -> None:
    """Write nanoseconds into an existing builtin_interfaces/Time (no new message)."""
    stamp.sec, stamp.nanosec = divmod(t_ns, 1_000_000_000)


def stamp_ns(stamp: Time) -> int:
    """Return the nanoseconds of a builtin_interfaces/Time (a header stamp)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


# --- start conditions -------------------------------------------------------------------

def conditions_met(node: Node, conditions: list[tuple[str, int]], publishers) -> bool:
    """Whether every ``topic>=N`` start condition holds.

    On a topic the node publishes itself, N counts the subscriptions matched to its
    publisher (they will get the first sample); on any other topic, the subscriptions
    the graph shows.
    """
    own = {p.topic_name: p for p in publishers}
    for topic, count in conditions:
        name = node.resolve_topic_name(topic)
        pub = own.get(name)
        have = pub.get_subscription_count() if pub else node.count_subscribers(name)
        if have < count:
            return False
    return True


# --- what each reader lost (issue 18) ------------------------------------------------------

class ReaderLoss:
    """Where one reader's samples of a stream went: taken, or missed and why.

    A best-effort sample can miss a reader in three places, each counted apart so that a
    loss names its place:

    - ``lost``: the middleware saw it never arrive: rmw's message-lost event, which Fast
      DDS raises when a writer's sequence numbers skip at the reader (a transport queue
      overflowed, e.g. a shared-memory port's 512 descriptors; measured here);
    - ``overwritten``: it arrived, but the keep-last history (``depth``) was full and a
      newer sample replaced it before the node took it. Fast DDS raises nothing for that
      (measured): it is the gaps in the publication sequence numbers of the samples
      taken, less ``lost``;
    - ``before_start``: the writer sent it before this reader had matched the writer
      (the writer's sequence number of the first sample taken, less one): the reader
      was not yet listening. Fast DDS raises nothing for that either. (A history that
      overflowed before the first take counts its overwritten samples here too: the
      sequence numbers cannot tell them apart.)

    ``max_backlog`` is the most samples one poll took (against ``depth``; with those
    that arrived while it took them). A reader whose take gives no message info (a
    callback of the EventsExecutor) counts ``missed`` from the stamps instead
    (``stamp_gap``); the sequence counts stay None.
    """

    def __init__(self, topic: str, depth: int):
        self.topic = topic
        self.depth = depth
        self.taken = 0
        self.lost = 0
        self.skipped = 0  # sequence-number gaps between samples taken (lost + overwritten)
        self.before_start = 0
        self.max_backlog: int | None = None  # known only to a reader that polls
        self.writers = 0  # writers whose sequence began (a restart, a second publisher)
        self.first_stamp_ns: int | None = None
        self._last_seq: int | None = None
        self._sequenced = False
        self.stamp_missed = 0

    def on_lost(self, info) -> None:
        """Take a message-lost event (``total_count`` is cumulative: keep the largest)."""
        self.lost = max(self.lost, int(info.total_count))

    def took(self, info: dict | None, stamp_ns: int | None = None) -> None:
        """Count one sample taken, with its message info (sequence number) if any."""
        self.taken += 1
        if stamp_ns is not None and self.first_stamp_ns is None:
            self.first_stamp_ns = stamp_ns
        seq = (info or {}).get('publication_sequence_number')
        if not seq:
            return
        self._sequenced = True
        last = self._last_seq
        if last is None or seq <= last:
            # A writer's first sample here (or a new writer: sequences start at 1).
            self.writers += 1
            self.before_start += seq - 1
        else:
            self.skipped += seq - last - 1
        self._last_seq = seq

    def backlog(self, n: int) -> None:
        """Note that one take found ``n`` samples waiting."""
        if self.max_backlog is None or n > self.max_backlog:
            self.max_backlog = n

    def stamp_gap(self, steps: int) -> None:
        """Count ``steps`` samples missing between two stamps (readers without info)."""
        self.stamp_missed += steps

    @property
    def overwritten(self) -> int | None:
        """Samples that arrived but were replaced in the history before the take."""
        if not self._sequenced:
            return None
        return max(0, self.skipped - self.lost)

    @property
    def missed(self) -> int:
        """Samples of the run this reader did not take once it listened."""
        return max(self.skipped, self.lost) if self._sequenced else max(
            self.stamp_missed, self.lost)

    def as_dict(self) -> dict:
        """Return the counts (the reports' ``readers`` entries)."""
        return {'topic': self.topic, 'depth': self.depth, 'taken': self.taken,
                'lost': self.lost, 'overwritten': self.overwritten,
                'before_start': self.before_start if self._sequenced else None,
                'missed': self.missed, 'max_backlog': self.max_backlog,
                'writers': self.writers if self._sequenced else None,
                'first_stamp_s': (self.first_stamp_ns / 1e9
                                  if self.first_stamp_ns is not None else None)}

    def values(self, prefix: str | None = None) -> dict:
        """Diagnostics values ``<topic>.<count>`` (None counts left out)."""
        prefix = prefix or self.topic.lstrip('/')
        return {f'{prefix}.{k}': v for k, v in self.as_dict().items()
                if k != 'topic' and v is not None}

    def cause(self) -> str:
        """Say where the missed samples went, in words (empty when none)."""
        from panto_ros.analysis.losses import cause
        return cause(self.as_dict())


def lost_events(loss: ReaderLoss):
    """SubscriptionEventCallbacks counting message-lost events into ``loss``.

    For a subscription the executor serves. A polled one (``PolledGroup``) reads the
    event itself (``PolledLost``): in a wait set the event's condition stays triggered
    while samples wait unread, and the executor spun at 56-76 % of a core between two
    polls (measured), enough SCHED_FIFO time to make the kernel throttle every realtime
    thread for 50 ms each second.
    """
    from rclpy.event_handler import SubscriptionEventCallbacks
    return SubscriptionEventCallbacks(message_lost=loss.on_lost)


class PolledLost:
    """The message-lost status of a polled subscription, read when the node polls it.

    rclpy's EventHandler gives its status only to an executor that waited on it, so this
    holds the event handle itself (what EventHandler wraps) and takes it directly.
    """

    def __init__(self, sub, loss: ReaderLoss):
        from rclpy.event_handler import QoSSubscriptionEventType
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self.loss = loss
        with sub.handle:
            self._event = _rclpy.EventHandle(
                sub.handle, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)

    def poll(self) -> None:
        """Take the event's status (cumulative count) into the loss counts."""
        if self._event is None:
            return
        with self._event:
            info = self._event.take_event()
        if info is not None:
            self.loss.on_lost(info)

    def destroy(self) -> None:
        """Release the event (before its subscription goes)."""
        if self._event is not None:
            self._event.destroy_when_not_in_use()
            self._event = None


def readers_matched(subs) -> bool:
    """Whether every subscription has matched at least one publisher (its own side).

    A writer counts a reader as matched when it has discovered it; the reader may
    discover the writer tens of ms later, and until then it drops what the writer sends
    (measured: 54 samples at 1 kHz). A listener says it is ready only once its readers
    have matched.
    """
    return all(s.get_publisher_count() >= 1 for s in subs)


# --- diagnostics ------------------------------------------------------------------------

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                          DiagnosticStatus.STALE)


def status(name: str, level: bytes, message: str, values: dict,
           hardware_id: str = '') -> DiagnosticStatus:
    """Build a DiagnosticStatus (level OK, WARN, ERROR or STALE), values as strings."""
    s = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    s.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return s


def status_name(node, what: str) -> str:
    """Return the name of ``node``'s status ``what``: its path, then what it is about.

    ``pantograph_sim: loop`` in the root namespace, ``pantograph_1/pantograph_sim: loop``
    in ``/pantograph_1``: the N pantographs of a run share /diagnostics, so each status
    says whose it is (the diagnostic_aggregator's path convention).
    """
    return f'{node.get_fully_qualified_name().lstrip("/")}: {what}'


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def clean_json(value):
    """Replace NaN and infinities by None so the JSON is standard."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    return value


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as JSON, creating the folder; atomic rename."""
    import os
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = f'{path}.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        json.dump(clean_json(data), f, indent=2, sort_keys=True)
        f.write('\n')
    os.replace(tmp, path)


def write_report(node, path: str, data: dict, what: str) -> bool:
    """Write a report with ``write_json``; a failure is one ERROR line, not a traceback.

    A report goes into the bag folder, which may be unwritable or on a full disk: the
    recorder states that failure; the other nodes say only that their report is missing.
    """
    try:
        write_json(path, data)
    except OSError as exc:
        node.get_logger().error(f'{what} not written: {path}: {exc.strerror or exc}')
        return False
    return True


# --- who publishes ------------------------------------------------------------------------

#: The node names of one panto_ros run; two of one name on a domain are two runs.
PANTO_NODES = ('pantograph_sim', 'catenary', 'quality_monitor', 'recorder')


class GraphWatch:
    """What the ROS graph shows on a node's input topics: wrong types, foreign publishers.

    DDS never matches a publisher whose type differs from the subscription's, and drops
    its samples without a word; and rclpy (Jazzy) gives a sample no publisher identity
    (its message_info holds timestamps and sequence numbers only). So the node looks at
    the graph (``get_publishers_info_by_topic``: node name, topic type, endpoint gid):

    - a publisher of another type on a watched topic is a WARN (topic, type, node);
    - ``pin`` takes the publishers of the right type at the start of the run as the
      run's own; a later one, of another gid, is foreign (another run's node, a tool):
      an ERROR naming the topic and the node, and a reason the run is degraded;
    - two nodes of one panto_ros name (``PANTO_NODES``) in the node's namespace are
      two runs on the domain: an ERROR and a reason too.

    ``check`` runs with the diagnostics (1 Hz); each finding is logged once.
    """

    def __init__(self, node, topics: dict[str, str]):
        self.node = node
        self.topics = {node.resolve_topic_name(t): typ for t, typ in topics.items()}
        self.pinned: dict[str, set[bytes]] = {}
        self.wrong: dict[tuple, str] = {}
        self.foreign: dict[tuple, str] = {}
        self.twins: dict[str, str] = {}
        self._wanted: set[str] = set()

    def _infos(self, topic: str):
        try:
            return self.node.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 (the graph is gone at shutdown)
            return []

    def pin(self, topic: str) -> bool:
        """Take the publishers now on ``topic`` as the run's; False if the graph shows none.

        Called when the topic's first sample of the run arrives (the graph may lag the
        sample by a little: then the next sample pins).
        """
        name = self.node.resolve_topic_name(topic)
        gids = {bytes(i.endpoint_gid) for i in self._infos(name)
                if i.topic_type == self.topics[name]}
        if gids:
            self.pinned[name] = gids
            self._wanted.discard(name)
        else:
            self._wanted.add(name)  # check() tries again
        return bool(gids)

    def has_foreign(self, topic: str | None = None) -> bool:
        """Whether a foreign publisher (on ``topic``, or any) or a twin node was seen."""
        if topic is None:
            return bool(self.foreign or self.twins)
        name = self.node.resolve_topic_name(topic)
        return any(k[0] == name for k in self.foreign)

    def check(self) -> None:
        """Look at the graph now; log what is new."""
        for name in list(self._wanted):
            self.pin(name)
        for name, typ in self.topics.items():
            for info in self._infos(name):
                gid = bytes(info.endpoint_gid)
                who = _node_label(info)
                if info.topic_type != typ:
                    self._found(self.wrong, (name, gid), f'{name}: a publisher of type '
                                f'{info.topic_type} from {who} (expected {typ}); DDS drops '
                                'its samples', error=False)
                elif name in self.pinned and gid not in self.pinned[name]:
                    self._found(self.foreign, (name, gid), f'{name}: foreign publisher '
                                f"{who}, not of this run (its samples are not the run's)",
                                error=True)
        try:
            nodes = self.node.get_node_names_and_namespaces()
        except Exception:  # noqa: BLE001
            nodes = []
        ns = self.node.get_namespace()
        for pname in PANTO_NODES:
            n = sum(1 for nm, nsp in nodes if nm == pname and nsp == ns)
            if n > 1:
                full = ns.rstrip('/') + '/' + pname
                self._found(self.twins, (full,), f'{n} nodes named {full} on this domain: '
                            'another panto_ros run shares it', error=True)

    def _found(self, table: dict, key: tuple, text: str, error: bool) -> None:
        known = table.get(key)
        table[key] = text
        if known == text:
            return
        log = self.node.get_logger()
        (log.error if error else log.warning)(text)

    def values(self) -> dict[str, str]:
        """Diagnostics values: ``wrong_type`` and ``foreign`` (empty when none)."""
        return {'wrong_type': '; '.join(self.wrong.values()),
                'foreign': '; '.join([*self.foreign.values(), *self.twins.values()])}

    def level(self) -> bytes | None:
        """ERROR for foreign publishers or twins, WARN for wrong types, else None."""
        if self.foreign or self.twins:
            return ERROR
        if self.wrong:
            return WARN
        return None


def _node_label(info) -> str:
    name = info.node_name
    if not name or name.startswith('_NODE_NAME_UNKNOWN'):
        return f'an unnamed node (gid {bytes(info.endpoint_gid).hex()[:16]})'
    ns = info.node_namespace if info.node_namespace not in ('', '_NODE_NAMESPACE_UNKNOWN_') \
        else '/'
    return f'node {ns.rstrip("/")}/{name}'


# --- main -------------------------------------------------------------------------------

class PantoNode(Node):
    """Base of the panto_ros nodes: a finish hook and a way to end the run itself."""

    #: Exceptions of the node's construction that are user errors (exit 2, no traceback)
    #: besides ConfigError, ParameterException and ValueError.
    start_errors: tuple[type[Exception], ...] = ()
    #: The node needs the wait-set executor (see make_executor).
    needs_wait_set = False

    def __init__(self, name: str):
        super().__init__(name)
        self.done = False
        self.exit_code = 0
        self.activity = 0  # callbacks served; the drain at shutdown watches it

    def finish(self, interrupted: bool) -> None:
        """Flush what the node owes (acks, reports) before it is destroyed."""

    def idle(self) -> None:
        """Run between two spin_once calls of run_node's loop (at least every 0.1 s).

        A second path to the node's supervision that does not depend on the executor's
        timer machinery (the EventsExecutor's timers run on its own timer thread).
        Must be cheap: it runs after every callback.
        """


def every(node_timer_s: float):
    """Wrap a supervision method so it runs at most once per ``node_timer_s`` (wall).

    The method is then called both by its executor timer and by ``PantoNode.idle``:
    whichever comes first in a period runs it, so a stalled timer cannot stop it.
    """
    def wrap(method):
        attr = f'_{method.__name__}_at'

        def run(self, *args):
            now = time.monotonic()
            if now - getattr(self, attr, -1e9) < node_timer_s * 0.5:
                return None
            setattr(self, attr, now)
            return method(self, *args)
        run.__name__ = method.__name__
        run.__doc__ = method.__doc__
        run.overdue = lambda self: time.monotonic() - getattr(self, attr, -1e9) > \
            2.5 * node_timer_s
        return run
    return wrap


def make_executor(node: PantoNode | None = None):
    """Return the executor for ``node``: the one policy of every panto_ros node.

    PANTO_EXECUTOR names it: 'events' (default) is rclpy.experimental.EventsExecutor
    (C++ event queue, much less overhead per callback than the wait-set executor: 3-4x
    the lockstep steps/s measured here); 'single' is the classic SingleThreadedExecutor.
    A node with ``needs_wait_set`` (raw subscriptions, which the EventsExecutor cannot
    take: SystemError in its spin) always gets the SingleThreadedExecutor.
    """
    import os
    kind = os.environ.get('PANTO_EXECUTOR', 'events')
    if kind not in ('events', 'single'):
        raise ConfigError(f'PANTO_EXECUTOR={kind!r}: expected single or events')
    if kind == 'single' or getattr(node, 'needs_wait_set', False):
        return SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy without the backported EventsExecutor
        print('[WARN] rclpy has no EventsExecutor; using SingleThreadedExecutor',
              file=sys.stderr, flush=True)
        return SingleThreadedExecutor()
    return EventsExecutor()


def take_pending(sub, callback) -> tuple[int, float]:
    """Take every sample waiting in ``sub``'s reader, oldest first, into ``callback``.

    A safety net for a lost executor wake-up: rclpy's EventsExecutor takes exactly as
    many samples as the middleware's new-data callback reported (rmw_fastrtps counts
    the reader's unread samples and marks them read). A sample that count misses stays
    in the reader with no event to fetch it, and every later event then takes the
    oldest sample, one behind: a lockstep loop waiting for that sample, or for the
    answer to its re-send, stalls. Called from a timer when an answer is overdue, this
    takes what is there. A sample is taken once whoever takes it (an executor whose
    take then finds nothing skips the callback), so the order of the loop is kept.
    Returns the number of samples taken and how long (s) the oldest of them had been
    in the reader (its DDS reception time; 0.0 when none): a sample that waited for
    longer than the executor's own cycle was never announced to it.
    """
    oldest = 0.0

    def one(msg, info) -> None:
        nonlocal oldest
        received = info.get('received_timestamp') or 0
        if received:
            oldest = max(oldest, (time.time_ns() - received) / 1e9)
        callback(msg)
    return take_all(sub, one, sys.maxsize), oldest


class PolledGroup(CallbackGroup):
    """A callback group the executor never waits on: the node polls its members.

    rclpy's wait-set executors wait only on entities whose group ``can_execute`` them;
    these never are, so their samples stay in the middleware's queue until the node
    takes them (``take_all``), e.g. from a timer: the executor then wakes at the poll
    rate instead of once per sample (the node needs ``needs_wait_set``).
    """

    def can_execute(self, entity) -> bool:
        """Never: the entity is polled."""
        return False

    def beginning_execution(self, entity) -> bool:
        """Never: the entity is polled."""
        return False

    def ending_execution(self, entity) -> None:
        """Nothing began."""


def polled_only(msg) -> None:
    """Fail: a polled subscription's callback (PolledGroup) is never executed."""
    raise AssertionError('a polled subscription was executed')


def take_all(sub, callback, limit: int) -> int:
    """Take up to ``limit`` samples waiting in ``sub``'s reader into ``callback``.

    ``callback(msg, info)`` gets each sample (the raw bytes for a ``raw`` subscription)
    and its message info (``received_timestamp``, ``source_timestamp``), oldest first;
    returns how many were taken. ``limit`` bounds one poll, so one busy topic cannot
    starve the others.
    """
    n = 0
    handle, cls, raw = sub.handle, sub.msg_type, sub.raw
    with handle:
        take = handle.take_message
        while n < limit:
            got = take(cls, raw)
            if got is None:
                break
            n += 1
            callback(*got)
    return n


def drain(executor, node: PantoNode, quiet_s: float = 0.05, limit_s: float = 2.0) -> None:
    """Serve queued callbacks until none arrive for ``quiet_s`` (at most ``limit_s``)."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        before = node.activity
        executor.spin_once(timeout_sec=quiet_s)
        if node.activity == before:
            return


def _process_priority() -> None:
    """Apply PANTO_RT_PRIORITY (SCHED_FIFO) before rclpy starts its threads.

    Set before rclpy.init, it is inherited by every thread created afterwards: the
    middleware's receive threads and the executor, which carry the loop's samples. The
    run plan (panto_ros.run.plan._node_env) sets it in realtime mode.
    """
    import os
    text = os.environ.get('PANTO_RT_PRIORITY', '')
    if not text:
        return
    try:
        prio = int(text)
        if prio > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (ValueError, OSError, AttributeError) as exc:
        print(f'[WARN] PANTO_RT_PRIORITY={text}: SCHED_FIFO refused ({exc}); normal '
              'scheduling', file=sys.stderr, flush=True)


class _MemoryTrace:
    """PANTO_TRACEMALLOC=<seconds>: where a node's heap grows (a debugging aid).

    tracemalloc starts with the node; a first snapshot is taken ``seconds`` after the
    start (the steady state) and at exit the 15 allocation sites that grew most since
    then go to stderr, with the RSS growth. Off unless the variable is set (tracing
    costs CPU on every allocation: a traced monitor slowed a lockstep run eightfold).
    RSS growth much larger than the traced growth is native memory (the middleware's
    sample pools, the allocator), not Python objects.
    """

    def __init__(self, name: str, after_s: float):
        import tracemalloc
        self.tracemalloc = tracemalloc
        self.name = name
        self.after = time.monotonic() + after_s
        self.base = None
        self.rss0 = 0
        tracemalloc.start(8)

    @classmethod
    def from_environment(cls, name: str) -> '_MemoryTrace | None':
        text = os.environ.get('PANTO_TRACEMALLOC')
        if not text:
            return None
        return cls(name, float(text))

    @staticmethod
    def _rss() -> int:
        with open('/proc/self/statm') as f:
            return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE')

    def poll(self) -> None:
        if self.base is None and time.monotonic() >= self.after:
            self.base = self.tracemalloc.take_snapshot()
            self.rss0 = self._rss()

    def report(self) -> None:
        if self.base is None:
            print(f'[tracemalloc] {self.name}: ended before the first snapshot',
                  file=sys.stderr, flush=True)
            return
        now = self.tracemalloc.take_snapshot()
        lines = [f'[tracemalloc] {self.name}: RSS {(self._rss() - self.rss0) / 1e6:+.1f} MB, '
                 f'traced {self.tracemalloc.get_traced_memory()[0] / 1e6:.1f} MB; '
                 'growth by site:']
        for stat in now.compare_to(self.base, 'traceback')[:15]:
            # Newest frame first (a tracemalloc traceback runs oldest to newest).
            frames = ' <- '.join(f'{fr.filename.rsplit("/", 2)[-1]}:{fr.lineno}'
                                 for fr in reversed(stat.traceback[-4:]))
            lines.append(f'  {stat.size_diff / 1e3:+9.1f} kB {stat.count_diff:+7d} {frames}')
        print('\n'.join(lines), file=sys.stderr, flush=True)


#: A stop signal this long after the first ends a winding-down node at once (run_node).
REPEAT_S = 1.0


def run_node(factory: Callable[[], PantoNode], args=None, *, drain_on_stop: bool = False) -> int:
    """Run a node until it is done or signalled; always destroy it and shut down.

    SIGINT and SIGTERM are handled here rather than by rclpy's handlers so that the
    node can still publish and wait for acknowledgements in ``finish`` (rclpy's own
    handlers shut the context down first), and they stay handled after it returns: a
    second Ctrl-C while the process exits (a recorder closing its bag) is ignored.
    ``drain_on_stop`` serves the callbacks already queued before finishing, so a
    monitor loses none of the last samples. A node with a ``wind_down()`` (rig_bridge,
    virtual_rig) goes on spinning after the first signal while it returns True: a rig
    parks before its bridge exits. A signal more than REPEAT_S after the first (Ctrl-C
    again, launch's SIGTERM) ends it at once; one sooner is the same request (``ros2
    launch`` forwards the terminal's SIGINT, which its nodes took already).
    """
    stop = threading.Event()
    signals = []
    _process_priority()
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=SignalHandlerOptions.NO)

    def on_signal(signum, frame):
        signals.append(time.monotonic())
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    node = None
    code = 0
    try:
        node = _build_node(factory)
        if isinstance(node, int):
            code, node = node, None
            return code
        code = _spin(node, stop, signals, drain_on_stop)
    except KeyboardInterrupt:
        if node is not None and rclpy.ok():
            node.finish(interrupted=True)
    except ExternalShutdownException:
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        _ignore_late_signals()
    return code


def _build_node(factory: Callable[[], PantoNode]) -> PantoNode | int:
    """Return the node, or the exit status after naming what was wrong with its config."""
    try:
        return factory()
    except (ConfigError, ParameterException, ValueError,
            *getattr(factory, 'start_errors', ())) as exc:
        # A bad model config or parameter file: say which, exit 2 (no traceback).
        # An error may carry its own exit code and label (the recorder's write
        # failure: EXIT_WRITE_FAILED).
        label = getattr(exc, 'label', 'configuration')
        print(f'[ERROR] {label}: {exc}', file=sys.stderr, flush=True)
        return getattr(exc, 'exit_code', 2)


def _spin(node: PantoNode, stop: threading.Event, signals: list, drain_on_stop: bool) -> int:
    """Spin ``node`` until it is done or stopped, let it finish; its exit status.

    Stopped: ``stop`` set and the node's ``wind_down()`` (if it has one) done, or a
    signal came more than REPEAT_S after the first (``signals``: their times).
    """
    node.stop_event = stop
    executor = make_executor(node)
    executor.add_node(node)
    trace = _MemoryTrace.from_environment(node.get_name())
    wind_down = getattr(node, 'wind_down', None)
    while rclpy.ok() and not node.done:
        again = signals and signals[-1] - signals[0] > REPEAT_S
        if stop.is_set() and (wind_down is None or again or not wind_down()):
            break
        executor.spin_once(timeout_sec=0.1)
        node.idle()
        if trace is not None:
            trace.poll()
    if trace is not None:
        trace.report()
    if drain_on_stop and rclpy.ok():
        drain(executor, node)
    if rclpy.ok():
        node.finish(interrupted=stop.is_set())
    return node.exit_code


def _ignore_late_signals() -> None:
    """Ignore SIGINT and SIGTERM from here on: the process is exiting.

    rclpy's shutdown leaves SIGINT at its default action, which would kill the exiting
    process on a late second Ctrl-C. SIG_IGN, not a Python handler: interpreter
    finalisation resets Python handlers to the default action (and so a late signal
    killed a closing recorder under load), but it leaves an ignored signal ignored.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
