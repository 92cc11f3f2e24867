"""The ``recorder`` node: records topics into a rosbag2 bag folder (MCAP storage).

It behaves like ``ros2 bag record`` for what this project needs (rosbag2 jazzy,
``rosbag2_transport/recorder.cpp`` and ``rosbag2_storage/qos.cpp``):

- discovers topics every ``discovery_period_s`` and subscribes to each new one with a
  generic subscription of its type created with ``raw=True``, so the exact CDR bytes that
  arrived are stored (re-serializing can add padding that strict readers reject);
- requests the QoS ``ros2 bag record`` requests: reliable only if every publisher offers
  reliable, transient-local only if every one does (else best effort / volatile), keep-last
  with a deep queue (``queue_depth``), and stores the publishers' offered profiles;
- writes the middleware's receive time as log time and the sender's source timestamp as
  publish time (as rosbag2 jazzy does), falling back to the wall clock; with
  ``use_sim_time`` the log time is the node's (simulation) clock when the sample is
  taken, as in rosbag2 (here within ``poll_period_s`` of its arrival);
- on SIGINT or SIGTERM closes the bag cleanly (never in the middle of a write), logs the
  messages recorded per topic, and keeps them in metadata.yaml.

Throughput: the subscriptions are polled, not waited on. They sit in a callback group
that never lets the executor wait on them (:class:`PolledGroup`), and a timer takes every
queued sample of every topic each ``poll_period_s`` (``take_message`` on the handles),
writing the batch in receive-time order. The middleware keeps up to ``queue_depth`` samples
per topic between polls and stamps each on arrival, so nothing is lost or re-timed; the
executor wakes at the poll rate instead of once per sample. A 1 kHz loop sends six topics
to the recorder, and a wake-up per sample cost it about 60 % of a core here
(``bench/bench_recorder.py`` measures both).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import json
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from panto_ros.bag import BagError, BagWriteError, BagWriter, msgdefs, qos
from panto_ros.nodes.common import (
    DIAGNOSTICS_QOS,
    OK,
    WARN,
    PantoNode,
    PolledGroup,
    PolledLost,
    ReaderLoss,
    polled_only,
    run_node,
    status,
    status_name,
    take_all,
)
from panto_ros.nodes.params import (
    HELD_RECORDED,
    HELD_RELEASED,
    RECORDER,
    RELEASE_HELD_SIGNAL,
    declare,
    on_set,
)

#: Samples taken per topic and poll at most, so one busy topic cannot starve the others.
DRAIN_LIMIT = 5000


class Recorder(PantoNode):
    """Record every (or the selected) topic's raw CDR messages into a bag folder."""

    start_errors = (BagError,)  # a bag folder refused at start: exit 2, no traceback
    needs_wait_set = True  # raw subscriptions: the EventsExecutor cannot take them

    def __init__(self):
        super().__init__('recorder')
        self.cfg = cfg = declare(self, RECORDER)
        self.bag_path = cfg.bag or time.strftime('panto_bag_%Y_%m_%d-%H_%M_%S',
                                                 time.gmtime())
        self.only = [self._expand(t) for t in cfg.topics if t]
        self.exclude = [self._expand(t) if not any(c in t for c in '*?[') else t
                        for t in cfg.exclude if t]
        self.depth = cfg.queue_depth
        self._closed = True  # until the writer exists (destroy_node closes it)
        self.writer = BagWriter(self.bag_path, overwrite=cfg.overwrite,
                                compression=cfg.compression,
                                flush_interval_s=cfg.flush_period_s)
        self._closed = False
        if cfg.run_id:
            self.writer.custom_data['run_id'] = cfg.run_id
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._subs = {}
        self._ignored: set[str] = set()
        self._polled = PolledGroup()
        #: Best-effort topics: what each reader missed and why (common.ReaderLoss).
        self.loss: dict[str, ReaderLoss] = {}
        self._lost: dict[str, PolledLost] = {}
        self._start = [self._expand(t) for t in cfg.start_topics if t]
        self._hold = {self._expand(t) for t in cfg.hold_topics if t}
        self._started = not (self._start and self._hold)
        self._held: set[str] = set()  # hold topics seen, waiting for the start topics
        self._latched: set[str] = set()
        #: panto run's RELEASE_HELD_SIGNAL came (the run stops before the loop started).
        self._release = False
        self._release_wait: tuple[float, list[str]] | None = None
        if threading.current_thread() is threading.main_thread():
            signal.signal(getattr(signal, RELEASE_HELD_SIGNAL), self._on_release)
        self.discover()
        # Housekeeping runs on the steady clock: with use_sim_time a stopped or slow
        # simulation clock must not stop discovery or flushing.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(cfg.discovery_period_s, self.discover,
                                                  clock=self._steady)
        self._flush_timer = self.create_timer(cfg.flush_period_s, self._flush,
                                              clock=self._steady)
        self._poll_timer = self.create_timer(cfg.poll_period_s, self.poll, clock=self._steady)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._diag_timer = self.create_timer(cfg.diagnostics_period_s,
                                             self._publish_diagnostics, clock=self._steady)
        self.add_on_set_parameters_callback(on_set(
            RECORDER, lambda: dataclasses.asdict(self.cfg), self._apply))
        what = ', '.join(self.only) if self.only else 'all topics'
        self.get_logger().info(f'recording {what} into {self.writer.folder}')

    # -------------------------------------------------------------- parameters
    def _expand(self, topic: str) -> str:
        from rclpy.expand_topic_name import expand_topic_name
        return expand_topic_name(topic, self.get_name(), self.get_namespace())

    def _apply(self, name: str, value) -> None:
        """Take a run-time parameter change (validated by params.on_set)."""
        self.cfg = dataclasses.replace(self.cfg, **{name: value})
        if name == 'discovery_period_s':
            self.destroy_timer(self._discovery_timer)
            self._discovery_timer = self.create_timer(value, self.discover,
                                                      clock=self._steady)
        elif name == 'poll_period_s':
            self.destroy_timer(self._poll_timer)
            self._poll_timer = self.create_timer(value, self.poll, clock=self._steady)
        elif name == 'diagnostics_period_s':
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(value, self._publish_diagnostics,
                                                 clock=self._steady)

    # -------------------------------------------------------------- discovery
    def _wanted(self, topic: str) -> bool:
        if self.only and topic not in self.only:
            return False
        return not any(topic == e or fnmatch.fnmatchcase(topic, e) for e in self.exclude)

    def discover(self) -> None:
        """Subscribe to every new wanted topic that has publishers."""
        if self._closed:
            return
        if self._sim_time and self.get_clock().now().nanoseconds == 0:
            return  # as rosbag2: with use_sim_time, record once /clock has started
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._ignored or not self._wanted(topic):
                continue
            if len(types) != 1:
                self.get_logger().warn(f'not recording {topic}: it has several types {types}')
                self._ignored.add(topic)
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: nothing to record yet
            if not self._started and topic in self._hold and all(
                    qos.from_rclpy(i.qos_profile)['durability'] == 'transient_local'
                    for i in infos):
                self._held.add(topic)  # nothing is lost waiting: it is latched
                continue
            self._subscribe(topic, types[0], infos)
        self._check_started()

    def _check_started(self) -> None:
        """Subscribe the held latched topics once every start topic is being recorded.

        ``start_topics`` (``panto run``: the loop's streams) must be subscribed and
        matched on the recorder's own side first: a writer counts a reader as matched
        before the reader has matched it, and the reader drops what comes meanwhile. The
        loop starts on the latched line/geometry's subscriptions (``hold_topics``), so it
        waits for this. Only those are held: a latched topic of a node that exits before
        the recorder (a rig's status when the run never started) is recorded at once.
        """
        if self._started:
            return
        for topic in self._start:
            sub = self._subs.get(topic)
            if sub is None or sub.get_publisher_count() < max(1, self.count_publishers(topic)):
                return
        self._started = True
        if self._start:
            self.get_logger().info(f'recording {", ".join(self._start)}: {HELD_RELEASED}: '
                                   f'{", ".join(sorted(self._hold))}')
        self._latched = set(self._held)
        for topic, types in self.get_topic_names_and_types():
            if topic in self._held and len(types) == 1:
                infos = self.get_publishers_info_by_topic(topic)
                if infos:
                    self._subscribe(topic, types[0], infos)
        self._held.clear()

    def _subscribe(self, topic: str, msg_type: str, infos) -> None:
        try:
            cls = msgdefs.python_class(msg_type)
        except BagError as exc:
            self.get_logger().warn(f'not recording {topic}: {exc}')
            self._ignored.add(topic)
            return
        offers = [qos.from_rclpy(i.qos_profile) for i in infos]
        request = qos.adapt_request_to_offers(offers, depth=self.depth)
        try:
            self.writer.add_topic(topic, msg_type, offers,
                                  type_hash=str(infos[0].topic_type_hash))
        except BagError as exc:
            self.get_logger().warn(f'not recording {topic}: {exc}')
            self._ignored.add(topic)
            return
        profile = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=request['depth'],
            reliability=(ReliabilityPolicy.RELIABLE if request['reliability'] == 'reliable'
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL
                        if request['durability'] == 'transient_local'
                        else DurabilityPolicy.VOLATILE))
        sub = self.create_subscription(cls, topic, polled_only, profile, raw=True,
                                       callback_group=self._polled)
        if request['reliability'] != 'reliable':
            self.loss[topic] = ReaderLoss(topic, request['depth'])
            self._lost[topic] = PolledLost(sub, self.loss[topic])
        self._subs[topic] = sub
        self.get_logger().info(
            f'recording {topic} [{msg_type}] ({request["reliability"]}, '
            f'{request["durability"]}, {len(infos)} publisher(s))')

    # -------------------------------------------------------------- recording
    def poll(self) -> int:
        """Take every queued sample of every topic and write them; return how many."""
        if self._closed or self.writer.failed:
            return 0
        if not self._started:
            self._check_started()
        if self._release:
            self._release_held()
        batch = []
        # With use_sim_time a sample's log time is the node's clock when it is taken (as
        # rosbag2 stamps it in its callback): one reading serves the whole poll.
        sim_now = self.get_clock().now().nanoseconds if self._sim_time else None
        for topic, sub in list(self._subs.items()):
            self._take(topic, sub, batch, sim_now)
        if batch:
            self._write(batch)
        if self._release_wait is not None:
            self._check_released()
        return len(batch)

    def _write(self, batch: list) -> None:
        self.activity += 1
        batch.sort(key=lambda item: item[0])
        write = self.writer.write
        try:
            for recv, topic, data, sent in batch:
                write(topic, data, recv, sent)
        except BagWriteError as exc:
            self._write_failed(exc)

    # -------------------------------------------------------------- release
    def _on_release(self, signum, frame) -> None:
        self._release = True  # a flag: the handler runs between two bytecodes

    def _release_held(self, why: str = 'stopping before the start topics all matched'
                      ) -> None:
        """Subscribe the held latched topics now, while their publishers still run.

        panto run asks for this (RELEASE_HELD_SIGNAL) before it stops a run whose loop
        never started (rig hardware that never came): its nodes go before the
        recorder, and their latched line geometry and rig status with them. ``finish``
        does the same for the topics still held at the end. ``poll`` then waits for
        their samples (``_check_released``, 1 s at most).
        """
        self._release = False
        if self._release_wait is not None:
            return  # one is being answered
        held = sorted(self._held)
        if held:
            self.get_logger().warning(f'{why}: recording the held latched topics {held} '
                                      'now')
            self._start, self._started = [], False
            self._check_started()
        self._release_wait = (time.monotonic() + 1.0,
                              [t for t in held if t in self._subs])

    def _check_released(self) -> None:
        """Say HELD_RECORDED once each released topic has its sample (1 s at most)."""
        end, topics = self._release_wait
        if time.monotonic() < end and any(self.counts.get(t, 0) == 0 for t in topics):
            return
        self._release_wait = None  # a later request is answered again
        got = ', '.join(f'{t}: {self.counts.get(t, 0)}' for t in topics) or 'none held'
        self.get_logger().info(f'{HELD_RECORDED}: {got}')

    def _take(self, topic: str, sub, batch: list, sim_now: int | None) -> None:
        loss = self.loss.get(topic)
        if loss is not None:
            self._lost[topic].poll()

        def one(data: bytes, info: dict) -> None:
            recv = sim_now if sim_now is not None else (
                info.get('received_timestamp') or time.time_ns())
            batch.append((recv, topic, data, info.get('source_timestamp') or recv))
            if loss is not None:
                loss.took(info)
        try:
            n = take_all(sub, one, DRAIN_LIMIT)
        except Exception:  # noqa: BLE001 (handle gone at shutdown: the executor stops)
            return
        if loss is not None and n:
            loss.backlog(n)

    def _write_failed(self, exc: BagWriteError) -> None:
        """Say once that the bag cannot be written, and end the recording (exit 5).

        The file keeps what was written (complete chunks, read by recovery) and
        metadata.yaml says why it ends (``custom_data: write_error``).
        """
        if self.exit_code == BagWriteError.exit_code:
            return
        self.exit_code = BagWriteError.exit_code
        self.done = True
        self.get_logger().error(f'cannot write the bag: {exc}; recording stopped. What was '
                                'written stays readable (panto analyze reads it, with the '
                                'loss stated)')

    def _publish_diagnostics(self) -> None:
        """Messages recorded and each best-effort reader's counts (WARN once one missed)."""
        if self._closed:
            return
        missed = [f'{t}: {loss.cause()}' for t, loss in self.loss.items() if loss.missed]
        values = {'messages': sum(self.counts.values()), 'run_id': self.cfg.run_id}
        for loss in self.loss.values():
            values.update(loss.values())
        level, text = (WARN, 'readers missed samples: ' + '; '.join(missed)) if missed \
            else (OK, f'{values["messages"]} messages in {self.writer.folder}')
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'recording'), level, text, values)]
        self.pub_diag.publish(msg)

    def _losses(self) -> None:
        """Keep each best-effort reader's counts in metadata.yaml (``reader_losses``)."""
        if self.loss:
            self.writer.custom_data['reader_losses'] = json.dumps(
                {t: loss.as_dict() for t, loss in self.loss.items()}, sort_keys=True)

    def _flush(self) -> None:
        self._losses()
        if not self._closed and not self.writer.failed:
            try:
                self.writer.flush()
            except BagWriteError as exc:
                self._write_failed(exc)

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded so far per topic."""
        return self.writer.message_counts

    def close(self) -> dict[str, int]:
        """Close the bag (idempotent) and log the messages recorded per topic."""
        if self._closed:
            return self.counts if hasattr(self, 'writer') else {}
        self._closed = True
        counts = self.counts
        self._losses()
        try:
            self.writer.close()
        except BagWriteError as exc:
            self._write_failed(exc)
        if self.writer.failed:
            return counts
        lines = ', '.join(f'{t}: {n}' for t, n in counts.items()) or 'no topics'
        msg = f'bag {self.writer.folder} closed: {sum(counts.values())} messages ({lines})'
        missed = [f'{t}: {loss.cause()}' for t, loss in self.loss.items() if loss.missed]
        if missed:
            msg += '; readers missed samples: ' + '; '.join(missed)
        try:
            self.get_logger().info(msg)
        except Exception:  # noqa: BLE001 (logging unavailable after shutdown)
            print(msg, file=sys.stderr)
        return counts

    def finish(self, interrupted: bool) -> None:
        """Take what is still queued, then close the bag.

        Latched topics still held (a start topic never came: the loop did not start)
        are recorded now, so the bag keeps the line geometry of a run that failed.
        """
        if self._held:
            self._release_held('the start topics never all matched')
        # Also a release panto run asked for and that is still waiting for its samples.
        while self._release_wait is not None and not self._closed \
                and not self.writer.failed:
            self.poll()
            time.sleep(0.01)
        self.poll()
        self.close()

    def destroy_node(self) -> None:
        """Close the bag (if finish did not run) before the node goes."""
        self.close()
        for lost in self._lost.values():
            lost.destroy()
        super().destroy_node()


def main(args=None) -> int:
    """Run the recorder until SIGINT or SIGTERM; close the bag either way.

    run_node turns both signals into a flag its spin loop checks, so a signal never
    lands in the middle of a write: the MCAP summary always matches its chunks.
    """
    return run_node(Recorder, args)


if __name__ == '__main__':
    sys.exit(main())
