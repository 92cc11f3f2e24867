"""quality_monitor: current-collection quality of the running loop, as it happens.

Pairs each ``contact_force`` sample with the ``train/odometry`` of its stamp (both
polled, taken raw and decoded a batch at a time) and feeds the pairs, in stamp order, to
the streaming indices of panto_ros.physics.quality over the whole run, the line's
evaluation window and a sliding window. Every ``diagnostics_period_s`` a
DiagnosticArray goes to /diagnostics (OK, WARN on a failed limit check, STALE before the
first sample); at shutdown it writes the report, whose verdict is ``panto analyze``'s on
the same samples. docs/hil_protocol.md, "The quality monitor", gives the details.
"""

from __future__ import annotations

import dataclasses
import json
import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from panto_ros.analysis import losses, verdict
from panto_ros.bag.decode import NotPlainCDR, decode_payloads
from panto_ros.bag.errors import BagError
from panto_ros.nodes.common import (
    DIAGNOSTICS_QOS,
    ERROR,
    LATCHED_QOS,
    OK,
    STALE,
    WARN,
    GraphWatch,
    PantoNode,
    PolledGroup,
    PolledLost,
    ReaderLoss,
    listener_qos,
    polled_only,
    readers_matched,
    run_node,
    stamp_ns,
    status,
    status_name,
    take_all,
    write_report,
)
from panto_ros.nodes.params import QUALITY_MONITOR, declare, on_set
from panto_ros.physics.quality import SlidingQuality, StreamingQuality, limit_checks

TYPE_NAMES = {WrenchStamped: 'geometry_msgs/msg/WrenchStamped', Odometry: 'nav_msgs/msg/Odometry'}
POLL_LIMIT = 5000  # samples taken per topic and poll at most
PENDING_LIMIT = 100_000  # unpaired samples kept (100 s at 1 kHz) while geometry is missing
FEED_BLOCK = 1000  # samples handed to the analysis at a time


class QualityMonitor(PantoNode):
    """Streaming quality indices and limit checks from contact_force and odometry."""

    needs_wait_set = True  # polled subscriptions (PolledGroup): the wait-set executor

    def __init__(self):
        super().__init__('quality_monitor')
        self.cfg = cfg = declare(self, QUALITY_MONITOR)
        self.add_on_set_parameters_callback(on_set(
            QUALITY_MONITOR, lambda: dataclasses.asdict(self.cfg), self._apply))

        qos = listener_qos(cfg.mode)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              DIAGNOSTICS_QOS)
        self._init_state()
        self.graph = GraphWatch(self, {'contact_force': 'geometry_msgs/msg/WrenchStamped',
                                       'train/odometry': 'nav_msgs/msg/Odometry',
                                       'line/geometry': 'std_msgs/msg/String'})
        self.diag_timer = self.create_timer(cfg.diagnostics_period_s,
                                            self._publish_diagnostics)
        # Subscriptions last: once they match, the loop may start (its start conditions
        # count them), so nothing slow may come after them.
        self._subscribe_streams(qos)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                 DIAGNOSTICS_QOS)
        # The latched line/geometry is subscribed once both readers have matched their
        # publishers (``listening``): the loop's start conditions count the geometry's
        # subscriptions, so t0 waits for a monitor that hears both streams.
        self.sub_geometry = None
        self._listen()
        self.get_logger().info(f'monitoring contact_force and train/odometry ({cfg.mode}), '
                               f'limits {cfg.limit_profile}')

    def _init_state(self) -> None:
        """Set the monitor's state: no geometry, no samples, nothing counted yet."""
        self.geometry = None
        self.whole = StreamingQuality(None, self.cfg.offline_threshold)
        self.evaluation = None
        self.sliding = None
        self.forces = {}
        self.odometry = {}
        self.queue = []  # paired samples waiting for the line geometry
        self.last_stamp = -1
        self.speed = float('nan')
        self.unpaired = 0
        self.nonfinite = 0
        self.undecodable = 0  # raw samples neither decoder could read
        self.first_stamp = None
        # The analyze-equivalent pass (docs/hil_protocol.md) and its inputs.
        self.last_force = -1
        self.last_odometry = -1
        self.force_count = 0  # unique contact_force stamps (t0 included)
        self.odometry_count = 0  # unique train/odometry stamps
        self.repeats = 0  # re-sent samples (a stamp already seen) ignored
        self._feed_f: tuple[list, list] = ([], [])
        self._feed_o: tuple[list, list, list] = ([], [], [])
        self._analysis = None
        self.peers: dict[str, dict[str, str]] = {}
        self._pinned_force = self._pinned_odometry = False

    def _subscribe_streams(self, qos) -> None:
        """Subscribe the two 1 kHz streams, polled and raw, and start polling them."""
        # The two 1 kHz streams are polled (as the recorder's): a wake-up per sample cost
        # the monitor about a third of a core in the 1 kHz loop, on the loop's cores.
        # They are taken raw and decoded a batch at a time (panto_ros.bag.decode): a
        # Python message object per sample was most of the rest of its cost.
        # Each reader counts what it took and what it missed, and why (ReaderLoss).
        polled = PolledGroup()
        self.loss = {'contact_force': ReaderLoss('contact_force', qos.depth),
                     'train/odometry': ReaderLoss('train/odometry', qos.depth)}
        self._polled = []
        for cls, topic, handle in ((WrenchStamped, 'contact_force', self._forces),
                                   (Odometry, 'train/odometry', self._odometries)):
            sub = self.create_subscription(cls, topic, polled_only, qos, callback_group=polled,
                                           raw=True)
            self._polled.append((sub, handle, self.loss[topic],
                                 PolledLost(sub, self.loss[topic])))
        self._poll_timer = self.create_timer(
            self.cfg.poll_period_s, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _listen(self) -> None:
        """Subscribe line/geometry once both stream readers have matched a publisher.

        A writer counts this reader as matched before the reader has matched the writer,
        and until then the reader drops what it is sent (the first 41 samples of a run
        were lost so): the loop starts on the geometry's subscription count instead.
        """
        if self.sub_geometry is not None or not readers_matched(
                [p[0] for p in self._polled]):
            return
        self.sub_geometry = self.create_subscription(String, 'line/geometry',
                                                     self._on_geometry, LATCHED_QOS)
        self.get_logger().info('contact_force and train/odometry matched: subscribed '
                               'line/geometry (the loop may start)')

    def poll(self) -> int:
        """Take every queued force and odometry sample (each topic in order).

        Pairing needs each topic in order only (``_paired``), so the forces of a poll
        may all come before its odometries.
        """
        self._listen()
        n = 0
        for sub, handle, loss, lost in self._polled:
            payloads: list[bytes] = []
            lost.poll()

            def one(data, info, out=payloads, took=loss.took):
                out.append(data)
                took(info)
            got = take_all(sub, one, POLL_LIMIT)
            n += got
            if payloads:
                loss.backlog(got)
                handle(sub, payloads)
        return n

    def _decoded(self, sub, payloads: list) -> dict | None:
        """Decode a batch of raw samples, or None to go one message at a time."""
        try:
            return decode_payloads(TYPE_NAMES[sub.msg_type], payloads, sub.topic_name)
        except NotPlainCDR:
            return None  # another encapsulation (XCDR2): rclpy decodes it
        except BagError as exc:
            self.get_logger().error(f'{sub.topic_name}: {exc}; decoding each sample',
                                    throttle_duration_sec=5.0)
            return None

    def _one_by_one(self, sub, payloads: list):
        """Yield the samples rclpy can decode; count and name the ones it cannot."""
        for data in payloads:
            try:
                yield deserialize_message(data, sub.msg_type)
            except Exception as exc:  # noqa: BLE001 (rclpy raises several types)
                self.undecodable += 1
                self.get_logger().error(f'{sub.topic_name}: a sample of {len(data)} bytes '
                                        f'does not decode ({exc}): ignored '
                                        f'({self.undecodable} so far)',
                                        throttle_duration_sec=5.0)

    def _forces(self, sub, payloads: list) -> None:
        block = self._decoded(sub, payloads)
        if block is None:
            for m in self._one_by_one(sub, payloads):
                self._first(self.loss['contact_force'], stamp_ns(m.header.stamp))
                self._force(stamp_ns(m.header.stamp), m.wrench.force.z)
            return
        stamps = block['stamp'].tolist()
        self._first(self.loss['contact_force'], stamps[0])
        for t, f in zip(stamps, block['force'][:, 2].tolist()):
            self._force(t, f)

    def _odometries(self, sub, payloads: list) -> None:
        block = self._decoded(sub, payloads)
        if block is None:
            for m in self._one_by_one(sub, payloads):
                self._first(self.loss['train/odometry'], stamp_ns(m.header.stamp))
                self._odometry(stamp_ns(m.header.stamp), m.pose.pose.position.x,
                               m.twist.twist.linear.x)
            return
        stamps = block['stamp'].tolist()
        self._first(self.loss['train/odometry'], stamps[0])
        for t, x, v in zip(stamps, block['position'][:, 0].tolist(),
                           block['linear'][:, 0].tolist()):
            self._odometry(t, x, v)

    @staticmethod
    def _first(loss: ReaderLoss, t: int) -> None:
        if loss.first_stamp_ns is None:
            loss.first_stamp_ns = t

    def _apply(self, name: str, value) -> None:
        """Take a run-time parameter change (validated by params.on_set)."""
        self.cfg = dataclasses.replace(self.cfg, **{name: value})
        if name == 'diagnostics_period_s':
            self.destroy_timer(self.diag_timer)
            self.diag_timer = self.create_timer(value, self._publish_diagnostics)

    # --- samples ------------------------------------------------------------------------

    def _on_geometry(self, msg: String) -> None:
        self.activity += 1
        try:
            geo = json.loads(msg.data)
        except ValueError:
            self.get_logger().error('line/geometry is not JSON: ignored')
            return
        first = self.geometry is None
        self.geometry = geo
        if first:
            self.graph.pin('line/geometry')
        if first:
            window = geo.get('evaluation_window')
            if window:  # an endless line's window is open: its end is null
                window = tuple(math.inf if w is None else float(w) for w in window)
            self.evaluation = (StreamingQuality(window, self.cfg.offline_threshold)
                               if window else None)
            length = self.cfg.window_length or geo.get('span') or geo.get('length')
            self.sliding = SlidingQuality(float(length))
            queued, self.queue = self.queue, []
            for sample in queued:
                self._add(*sample)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.activity += 1
        for st in msg.status:
            key = verdict.peer_key(st.name, self.get_namespace())
            if key is not None:
                self.peers[key] = {kv.key: kv.value for kv in st.values}

    def _force(self, t: int, f: float) -> None:
        self.activity += 1
        if t <= self.last_force:
            self.repeats += 1
            return
        if not self._pinned_force:
            # The first sample: the publishers now on the topic are the run's (when the
            # graph shows none yet, GraphWatch.check tries again).
            self._pinned_force = True
            self.graph.pin('contact_force')
        if not math.isfinite(f):
            self.nonfinite += 1
            return
        self.last_force = t
        self.force_count += 1
        self._feed_f[0].append(t / 1e9)
        self._feed_f[1].append(f)
        if len(self._feed_f[0]) >= FEED_BLOCK:
            self._feed()
        if t <= self.last_stamp:
            return
        odo = self.odometry.pop(t, None)
        if odo is None:
            self.forces[t] = f
        else:
            self._paired(t, f, *odo)

    def _odometry(self, t: int, x: float, v: float) -> None:
        self.activity += 1
        if t <= self.last_odometry:
            self.repeats += 1
            return
        self.last_odometry = t
        self.odometry_count += 1
        if not self._pinned_odometry:
            self._pinned_odometry = True
            self.graph.pin('train/odometry')
        for col, val in zip(self._feed_o, (t / 1e9, x, v)):
            col.append(val)
        if t <= self.last_stamp:
            return
        f = self.forces.pop(t, None)
        if f is None:
            self.odometry[t] = (x, v)
        else:
            self._paired(t, f, x, v)

    def _paired(self, t: int, f: float, x: float, v: float) -> None:
        # Each topic arrives in order, so a pair completes only after every older one
        # that will ever complete: older unpaired entries lost their partner.
        for table in (self.forces, self.odometry):
            if table:
                old = [k for k in table if k < t]
                self.unpaired += sum(1 for k in old if k > 0) if table is self.forces else 0
                for k in old:
                    del table[k]
        self.last_stamp = t
        self.speed = v
        if self.first_stamp is None:
            self.first_stamp = t
        if self.geometry is None:
            if len(self.queue) < PENDING_LIMIT:
                self.queue.append((t, f, x))
            return
        self._add(t, f, x)

    def _add(self, t: int, f: float, x: float) -> None:
        ts = t / 1e9
        self.whole.add(f, x, ts)
        if self.evaluation is not None:
            self.evaluation.add(f, x, ts)
        self.sliding.add(f, x)

    # --- the analyze-equivalent pass ----------------------------------------------------

    def _feed(self, final: bool = False) -> None:
        """Hand the buffered samples to the analysis (once the line geometry is known)."""
        import numpy as np

        from panto_ros.analysis.analyze import ForceAnalysis, Options
        if self._analysis is None:
            if self.geometry is None and not final:
                if len(self._feed_f[0]) > PENDING_LIMIT:  # no geometry for ever: no window
                    self.geometry = {}
                else:
                    return
            cut = self.cfg.filter_hz or None
            self._analysis = ForceAnalysis(Options(
                filter_hz=cut, window='default', profile=self.cfg.limit_profile,
                offline_threshold=self.cfg.offline_threshold, plots=False),
                self.geometry or {})
        if self._feed_o[0]:
            self._analysis.add_odometry(*(np.array(c) for c in self._feed_o))
            for c in self._feed_o:
                c.clear()
        if self._feed_f[0]:
            self._analysis.add_force(*(np.array(c) for c in self._feed_f))
            for c in self._feed_f:
                c.clear()

    def analysis(self) -> dict | None:
        """Finish the analyze-equivalent pass: the report ``panto analyze`` gives the bag."""
        self._feed(final=True)
        try:
            res = self._analysis.finish()
        except (ValueError, AttributeError) as exc:
            self.get_logger().warning(f'no final analysis: {exc}')
            return None
        rep = res.report.as_dict()
        rep['checks'] = res.checks
        rep.update({k: res.info[k] for k in ('speed_kmh', 'filter', 'window_source', 'gaps',
                                             'samples_total')})
        if res.info.get('zones'):   # a line with overlaps: inside them and the open spans
            rep['zones'] = res.info['zones']
        return rep

    def degradation(self) -> tuple[list[str], list[str]]:
        """Return (reasons, notes): why the samples cannot be trusted (analysis.verdict)."""
        loop, line = self.peers.get('loop'), self.peers.get('line')
        reasons, notes = verdict.loop_reasons(loop)
        more, more_notes = verdict.line_reasons(line)
        reasons += more
        notes += more_notes
        if loop and verdict.flag(loop, 'final'):
            more, more_notes = self._loss_reasons(loop, line)
            reasons += more
            notes += more_notes
            reasons += losses.wire_reasons(loop, line)
        else:
            notes.append('no final loop figures from pantograph_sim: sample counts not '
                         'checked')
        own = self.graph.values()['foreign']
        if own:
            reasons.append(f'quality_monitor: {own}')
        if self.nonfinite:
            reasons.append(f'{self.nonfinite} non-finite contact forces received')
        if self.undecodable:
            reasons.append(f'{self.undecodable} contact_force/train/odometry samples did not '
                           'decode')
        if not self.geometry:
            notes.append('no line/geometry received: no evaluation window, the whole '
                         'record is judged')
        return reasons, notes + verdict.scheduling_note(loop, reasons)

    def _loss_reasons(self, loop: dict, line: dict | None) -> tuple[list[str], list[str]]:
        """Return (reasons, notes) for the samples this monitor lacks, each with its place.

        A sample of the run can be missing here because the monitor was not listening
        yet (its first sample is after the stream's first), because its reader missed it
        (``ReaderLoss``: lost in transport or overwritten in the history), or because it
        was never sent (the catenary sends no odometry for the steps it bridged: a
        reason of the catenary's, noted here).
        """
        steps = int(verdict.number(loop, 'steps'))
        rate = verdict.number(loop, 'rate_hz', 0.0)
        bridged = int(verdict.number(line, 'gaps')) if line else 0
        reasons, notes = [], []
        for topic, have, want, first_step in (
                ('contact_force', self.force_count, steps + 1, 0),
                ('train/odometry', self.odometry_count, steps, 1)):
            loss = self.loss[topic]
            if have > want:
                reasons.append(f'quality_monitor: {have - want} more {topic} samples than '
                               f'the {steps} steps (another run on the domain?)')
                continue
            missing = want - have
            if not missing:
                continue
            entry = loss.as_dict()
            late = entry['before_start']
            if late is None and loss.first_stamp_ns is not None and rate > 0:
                # No sequence numbers: the stamps say how far into the stream it began.
                late = max(0, round(loss.first_stamp_ns * rate / 1e9) - first_step)
            late = min(late or 0, missing)
            if late:
                reasons.append(
                    f'quality_monitor was not listening at the start: {late} {topic} '
                    f'samples were sent before it had matched the writer (its first is at '
                    f't={(loss.first_stamp_ns or 0) / 1e9:.3f} s): a partial record, not a '
                    'loss of its reader')
            missed = min(loss.missed, missing - late)
            if missed:
                reasons.append(f'quality_monitor: {missed} of {want} {topic} samples lost '
                               'by its reader: '
                               f'{losses.cause(dict(entry, before_start=0)) or "gaps"}')
            unsent = missing - late - missed
            if unsent and topic == 'train/odometry' and unsent <= bridged:
                notes.append(f'{unsent} train/odometry samples never sent: the catenary '
                             f'bridged {bridged} steps (no odometry for a bridged step)')
            elif unsent:
                reasons.append(f'quality_monitor: {unsent} of {want} {topic} samples '
                               'missing without a gap its reader saw (never sent, or lost '
                               'after its last sample)')
        return reasons, notes

    # --- reports ------------------------------------------------------------------------

    def report(self, final: bool = False) -> dict:
        """Return the JSON report: whole run, evaluation and sliding windows, checks.

        ``final`` adds the analyze-equivalent ``analysis`` and the verdict on it.
        """
        if final and self.geometry is None and self.queue:
            self._without_geometry()
        speed_kmh = self.speed * 3.6 if math.isfinite(self.speed) else None
        out = {'limit_profile': self.cfg.limit_profile, 'speed_kmh': speed_kmh,
               'catenary': (self.geometry or {}).get('catenary'),
               'unpaired_samples': self.unpaired, 'nonfinite_samples': self.nonfinite,
               'undecodable_samples': self.undecodable,
               'first_stamp_s': self.first_stamp / 1e9 if self.first_stamp else None,
               'last_stamp_s': self.last_stamp / 1e9 if self.last_stamp >= 0 else None}
        out.update(self._indices(speed_kmh))
        main = out['evaluation'] or out['whole']
        reasons, notes = self.degradation()
        out['readers'] = {t: loss.as_dict() for t, loss in self.loss.items()}
        out.update({'run_id': self.cfg.run_id, 'notes': notes,
                    'counts': {'contact_force': self.force_count,
                               'train/odometry': self.odometry_count,
                               'paired': self.whole.n,
                               'repeats_ignored': self.repeats,
                               'steps': (int(verdict.number(self.peers['loop'], 'steps'))
                                         if 'loop' in self.peers else None)}})
        if final:
            out['analysis'] = self.analysis()
            judged = out['analysis'] or {}
        else:
            judged = main
        out.update(verdict.judge(judged.get('checks'), judged.get('samples', 0), reasons))
        return out

    def _without_geometry(self) -> None:
        """Take the queued samples as a run without windows: no line geometry came.

        Only at the end: a periodic report taken before a late geometry arrived (a
        frozen catenary, a slow discovery) must not decide that it never will.
        """
        self.geometry = {}
        self.sliding = SlidingQuality(self.cfg.window_length or 1.0)
        for sample in self.queue:
            self._add(*sample)
        self.queue = []

    def _indices(self, speed_kmh: float | None) -> dict:
        """Return the whole run's, the evaluation window's and the sliding indices."""
        out = {}
        whole = self.whole.report()
        whole.checks = limit_checks(whole, speed_kmh, self.cfg.limit_profile)
        out['whole'] = whole.as_dict()
        if self.evaluation is not None:
            ev = self.evaluation.report()
            ev.checks = limit_checks(ev, speed_kmh, self.cfg.limit_profile)
            out['evaluation'] = ev.as_dict()
        else:
            out['evaluation'] = None
        if self.sliding is not None:
            fm, s, lo, hi = self.sliding.stats()
            out['sliding'] = {'length': self.sliding.length, 'samples': self.sliding.n,
                              'fm': fm, 's': s, 'min': lo, 'max': hi}
        else:
            out['sliding'] = None
        return out

    def _publish_diagnostics(self) -> None:
        rep = self.report()
        main = rep['evaluation'] if rep['evaluation'] and rep['evaluation']['samples'] \
            else rep['whole']
        failed = [c['name'] for c in main['checks'] if not c['passed']]
        self.graph.check()
        if main['samples'] == 0:
            level, text = STALE, 'no samples yet'
        elif rep['degraded']:
            level, text = ERROR, 'degraded: ' + '; '.join(rep['reasons'])
        elif failed:
            level, text = WARN, 'limits exceeded: ' + ', '.join(failed)
        else:
            level, text = OK, f'Fm {main["fm"]:.1f} N, s {main["s"]:.1f} N'
        values = {}
        for part in ('whole', 'evaluation'):
            r = rep[part]
            if r:
                for k in ('fm', 's', 'min', 'max', 'stat_max', 'stat_min', 'offline_rate',
                          'loss_of_contact_percent', 'samples', 'distance'):
                    values[f'{part}.{k}'] = r[k]
        if rep['sliding']:
            for k in ('fm', 's', 'min', 'max', 'length'):
                values[f'sliding.{k}'] = rep['sliding'][k]
        for c in main['checks']:
            values[f'check.{c["name"]}'] = 'pass' if c['passed'] else 'FAIL'
        for loss in self.loss.values():
            values.update(loss.values())
        values.update({'verdict': rep['verdict'], 'run_id': self.cfg.run_id,
                       'listening': self.sub_geometry is not None, **self.graph.values()})
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status(status_name(self, 'current collection'), level, text, values,
                             hardware_id=str(rep['catenary'] or ''))]
        self.pub_diag.publish(msg)

    def destroy_node(self) -> None:
        """Release the message-lost events before their subscriptions go."""
        for p in self._polled:
            p[3].destroy()
        super().destroy_node()

    def finish(self, interrupted: bool) -> None:
        """Take what is still queued, print the report and write it as JSON."""
        while self.poll():
            pass
        self._publish_diagnostics()
        rep = self.report(final=True)
        if self.cfg.print_report:
            print(format_report(rep), flush=True)
        if self.cfg.report_path and write_report(self, self.cfg.report_path, rep,
                                                 'quality report'):
            self.get_logger().info(f'report written to {self.cfg.report_path}')


def _where(win, whole: str) -> str:
    """Return a report window in words (an endless line's window is open: end null)."""
    if not win:
        return whole
    if win[1] is None:
        return f'from {win[0]:g} m on'
    return f'{win[0]:g}-{win[1]:g} m'


def format_report(rep: dict) -> str:
    """Human-readable form of a monitor report."""
    lines = [f'current-collection quality ({rep.get("catenary") or "line"}, '
             f'{rep["speed_kmh"] or float("nan"):.1f} km/h):']
    for part in ('whole', 'evaluation'):
        r = rep.get(part)
        if not r:
            continue
        win = r.get('window')
        where = _where(win, 'whole run')
        lines.append(
            f'  {part:<10} ({where}, {r["samples"]} samples): Fm {_n(r["fm"])} N, '
            f's {_n(r["s"])} N, min {_n(r["min"])} N, max {_n(r["max"])} N, '
            f'Fm+3s {_n(r["stat_max"])} N, Fm-3s {_n(r["stat_min"])} N, off-line '
            f'{_n(100 * r["offline_rate"] if r["offline_rate"] is not None else None, 3)} %, '
            f'loss of contact {_n(r["loss_of_contact_percent"], 3)} %')
    sl = rep.get('sliding')
    if sl:
        lines.append(f'  sliding    (last {sl["length"]:g} m): Fm {_n(sl["fm"])} N, '
                     f's {_n(sl["s"])} N')
    ana = rep.get('analysis')
    if ana:
        win = ana.get('window')
        where = _where(win, 'whole record')
        lines.append(
            f'  analysis   ({where}, {ana["samples"]} samples, filter: {ana["filter"]}; as '
            f'panto analyze): Fm {_n(ana["fm"])} N, s {_n(ana["s"])} N, min '
            f'{_n(ana["min"])} N, max {_n(ana["max"])} N')
        main = ana
    else:
        main = rep.get('evaluation') or rep.get('whole') or {}
    for c in main.get('checks', []):
        lines.append(f'  [{"pass" if c["passed"] else "FAIL"}] {c["description"]}: '
                     f'{_n(c["value"])}')
    if 'verdict' in rep:
        lines += verdict.report_lines(rep)
    return '\n'.join(lines)


def _n(value, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return f'{value:.{digits}f}'


def main(args=None) -> int:
    """Entry point of ``ros2 run panto_ros quality_monitor``."""
    if not _load_analysis():
        return 0
    return run_node(QualityMonitor, args, drain_on_stop=True)


def _load_analysis() -> bool:
    """Import the analysis (scipy.signal) before the node exists; False if stopped meanwhile.

    The import takes seconds on a loaded machine. Done in a callback, it would stall
    the first samples of the run (a best-effort queue overflows); done in the node's
    constructor, the node's subscriptions could already count as matched for the
    loop's start conditions. A SIGINT or SIGTERM that comes meanwhile (a run stopped at
    its start) ends the process quietly instead of with a KeyboardInterrupt traceback.
    """
    import signal
    stopped = []
    previous = {sig: signal.signal(sig, lambda n, f: stopped.append(n))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        import scipy.signal  # noqa: F401

        from panto_ros.analysis import analyze  # noqa: F401
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return not stopped


if __name__ == '__main__':
    import sys
    sys.exit(main())
