"""Quality analysis of recorded contact force, streaming and memory bounded.

:class:`ForceAnalysis` is fed blocks of contact force (time, N), of train odometry
(time, position, speed) or a fixed speed, and optionally of panhead displacement. It
places every force sample on the track by interpolating the odometry at the sample's
time (linear; extrapolated with the reported speed outside the odometry's time range),
filters the force with the block-wise zero-phase low-pass of
:class:`panto_ros.analysis.stream.ZeroPhaseLowpass` and accumulates the physics core's
indices (:meth:`~panto_ros.physics.quality.StreamingQuality.add_block`), an envelope of the
force and of the panhead against distance, a histogram, a Welch spectrum and a close-up
of the first spans of the evaluation window. Nothing it keeps grows with the number of
samples, so an hour at 1 kHz costs what a minute does.

:func:`analyze_bag` runs it over a bag in one streaming pass (:mod:`.bagdata`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Callable
import warnings

import numpy as np

from panto_ros.analysis import stream
from panto_ros.physics import quality

MIN_RATE_SAMPLES = 64


@dataclass
class Options:
    """What to compute."""

    filter_hz: float | None = quality.DEFAULT_FILTER_HZ
    window: Any = 'default'  # 'default' (the line's), None (all) or (a, b) m
    profile: str = 'en50367'
    speed_kmh: float | None = None  # fixed speed instead of odometry
    start_position: float = 0.0  # track position at the first force sample (fixed speed)
    offline_threshold: float = 0.0
    spectrum_segment_s: float = 20.0
    zoom_spans: int = 3
    plots: bool = True


@dataclass
class Result:
    """Everything analyze prints and plots."""

    report: quality.QualityReport
    checks: list[dict]
    info: dict[str, Any]
    plot_data: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Return the JSON form."""
        rep = self.report.as_dict()
        rep['checks'] = self.checks
        return {'quality': rep, **self.info}


class _Odometry:
    """Recent odometry samples, enough to place the force samples still pending."""

    def __init__(self):
        self.t = np.zeros(0)
        self.x = np.zeros(0)
        self.v = np.zeros(0)
        self.first: tuple[float, float, float] | None = None
        self.ended = False

    def add(self, t, x, v):
        if t.size == 0:
            return
        if self.first is None:
            self.first = (float(t[0]), float(x[0]), float(v[0]))
        self.t = np.concatenate([self.t, t])
        self.x = np.concatenate([self.x, x])
        self.v = np.concatenate([self.v, v])

    @property
    def last_time(self) -> float:
        return float(self.t[-1]) if self.t.size else -math.inf

    def place(self, t: np.ndarray) -> np.ndarray:
        """Positions at times ``t`` (all <= last_time unless the odometry has ended)."""
        if self.t.size == 0:
            if self.first is None:
                raise ValueError('no odometry to place the contact force on the track')
        x = np.interp(t, self.t, self.x)
        before = t < self.t[0]
        if before.any():
            x[before] = self.x[0] + self.v[0] * (t[before] - self.t[0])
        after = t > self.t[-1]
        if after.any():
            x[after] = self.x[-1] + self.v[-1] * (t[after] - self.t[-1])
        return x

    def trim(self, t_done: float) -> None:
        """Forget samples no longer needed for times after ``t_done``."""
        k = int(np.searchsorted(self.t, t_done, side='right')) - 1
        if k > 0:
            self.t, self.x, self.v = self.t[k:], self.x[k:], self.v[k:]


class ForceAnalysis:
    """Streaming analysis of one contact-force record (see the module docstring)."""

    def __init__(self, options: Options, geometry: dict | None = None):
        self.opt = options
        self.geometry = geometry or {}
        self.window = self._window()
        self.odo = None if options.speed_kmh is not None else _Odometry()
        self._pend_t: list[np.ndarray] = []
        self._pend_f: list[np.ndarray] = []
        self._head_t: list[np.ndarray] = []
        self._head_z: list[np.ndarray] = []
        self.filter: stream.ZeroPhaseLowpass | None = None
        self.acc = quality.StreamingQuality(self.window, options.offline_threshold)
        # A line with overlaps (geometry ``overlaps``, tiled by ``period`` if endless):
        # the indices inside them and over the open spans, within the window.
        self._overlaps = [(float(o['start']), float(o['end']))
                          for o in self.geometry.get('overlaps') or []]
        self.zones = ({z: quality.StreamingQuality(self.window, options.offline_threshold)
                       for z in ('overlap', 'open')} if self._overlaps else {})
        self._zone_last = None   # the zone of the last sample fed (None: none yet)
        self.hist = stream.AdaptiveHistogram()
        self.env_raw = stream.Envelope()
        self.env_filt = stream.Envelope()
        self.env_head = stream.Envelope()
        self.spectrum: stream.WelchSpectrum | None = None
        zoom = self._zoom_range()
        self.zoom_force = stream.Zoom(*zoom)
        self.zoom_head = stream.Zoom(*zoom)
        self.t0 = None
        self.fs = None
        self.n_force = 0
        self.n_head = 0
        self.n_odometry = 0  # unique odometry stamps
        self.repeats = 0  # force samples that repeat the stamp before (re-sends)
        self._uniq_last = None
        self._odo_last = np.nan
        self.gaps = 0
        self.backward = 0
        self._last_t = None
        self._speed_sum = 0.0
        self._speed_n = 0
        self.first_x = None
        self.last_x = None
        self.first_t = None
        self.last_t = None

    # ------------------------------------------------------------------ setup
    def _window(self):
        w = self.opt.window
        if w == 'default':
            ev = self.geometry.get('evaluation_window')
            # An endless line's evaluation window is open: its end is null.
            return (float(ev[0]), math.inf if ev[1] is None else float(ev[1])) if ev else None
        return w

    def _zoom_range(self) -> tuple[float, float]:
        span = self.geometry.get('span')
        start = self.window[0] if self.window else self.geometry.get('start_position', None)
        if start is None:
            start = self.opt.start_position if self.opt.speed_kmh is not None else 0.0
        length = self.opt.zoom_spans * span if span else 100.0
        if self.window:
            length = min(length, self.window[1] - self.window[0])
        return float(start), float(start) + float(length)

    # ------------------------------------------------------------------ input
    def add_force(self, t: np.ndarray, f: np.ndarray) -> None:
        """Add contact-force samples (s, N) in time order.

        A sample with the stamp of the one before is a re-send of it (pantograph_sim
        sends an unanswered sample again): it is counted in ``repeats``, not used, so a
        bag gives the figures the live monitor gives.
        """
        if t.size == 0:
            return
        t, f = self._ordered(t, f)
        t, f = self._unique(t, f)
        if t.size == 0:
            return
        self._pend_t.append(t)
        self._pend_f.append(f)
        self.n_force += t.size
        self._resolve(final=False)

    def add_odometry(self, t: np.ndarray, x: np.ndarray, v: np.ndarray) -> None:
        """Add odometry samples: time (s), track position (m), speed (m/s)."""
        if self.odo is None or t.size == 0:
            return
        order = np.argsort(t, kind='stable')
        t, x, v = t[order], x[order], v[order]
        keep = np.diff(t, prepend=self._odo_last) != 0
        self._odo_last = float(t[-1])
        t, x, v = t[keep], x[keep], v[keep]
        self.n_odometry += t.size
        self.odo.add(t, x, v)
        self._speed_sum += float(np.sum(v))
        self._speed_n += v.size
        self._resolve(final=False)

    def add_head(self, t: np.ndarray, z: np.ndarray) -> None:
        """Add panhead displacement samples (s, m)."""
        if t.size == 0:
            return
        self._head_t.append(t)
        self._head_z.append(z)
        self.n_head += t.size
        self._resolve_head(final=False)

    def _unique(self, t, f):
        prev = self._uniq_last
        keep = np.diff(t, prepend=prev if prev is not None else np.nan) != 0
        self._uniq_last = float(t[-1])
        if not keep.all():
            self.repeats += int(t.size - np.count_nonzero(keep))
            t, f = t[keep], f[keep]
        return t, f

    def _ordered(self, t, f):
        if t.size > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind='stable')
            t, f = t[order], f[order]
        if self._last_t is not None and t[0] < self._last_t:
            self.backward += 1
        self._last_t = float(t[-1])
        return t, f

    # ------------------------------------------------------------------ processing
    def _ready_until(self, final: bool) -> float:
        if final or self.odo is None:
            return math.inf
        return self.odo.last_time

    def _place(self, t: np.ndarray) -> np.ndarray:
        if self.odo is None:
            v = self.opt.speed_kmh / 3.6
            return self.opt.start_position + v * (t - self.t0)
        return self.odo.place(t)

    def _take(self, ts: list, ys: list, until: float):
        if not ts:
            return None
        t = np.concatenate(ts)
        y = np.concatenate(ys)
        k = int(np.searchsorted(t, until, side='right')) if until < math.inf else t.size
        ts.clear()
        ys.clear()
        if k < t.size:
            ts.append(t[k:])
            ys.append(y[k:])
        return (t[:k], y[:k]) if k else None

    def _resolve(self, final: bool) -> None:
        if self.filter is None:
            n = sum(a.size for a in self._pend_t)
            if n < MIN_RATE_SAMPLES and not final:
                return
            if n == 0:
                return
            self._start(np.concatenate(self._pend_t))
        if self.odo is not None and self.odo.first is None and not final:
            return
        got = self._take(self._pend_t, self._pend_f, self._ready_until(final))
        if got is not None:
            t, f = got
            x = self._place(t)
            self._consume(*self.filter.push(f, t, x, f))
            if self.odo is not None:
                self.odo.trim(float(t[-1]))
        if final:
            self._consume(*self.filter.finish())
        self._resolve_head(final)

    def _start(self, t: np.ndarray) -> None:
        self.t0 = float(t[0])
        rate = self.geometry.get('rate_hz')
        if isinstance(rate, (int, float)) and rate > 0:
            # The line's own step rate (panto_ros geometry): the same however many of
            # the first samples a listener lost.
            self.fs = float(rate)
        else:
            dts = np.diff(t)
            dts = dts[dts > 0]
            self.fs = 1.0 / float(np.median(dts)) if dts.size else 1.0
        cutoff = self.opt.filter_hz
        if cutoff is not None and not cutoff < self.fs / 2:
            raise ValueError(f'filter cut-off {cutoff:g} Hz is not below the Nyquist '
                             f'frequency of the recorded force ({self.fs / 2:g} Hz); give '
                             f'--filter lower or --no-filter')
        self.filter = stream.ZeroPhaseLowpass(self.fs, cutoff)
        self.spectrum = stream.WelchSpectrum(self.fs, self.opt.spectrum_segment_s)

    def _consume(self, f_stat, t, x, f_raw) -> None:
        if t.size == 0:
            return
        if self.first_x is None:
            self.first_x, self.first_t = float(x[0]), float(t[0])
        # Steps across block boundaries count too (a skipped damaged chunk is a gap).
        steps = np.diff(t) if self.last_t is None else np.diff(t, prepend=self.last_t)
        self.last_x, self.last_t = float(x[-1]), float(t[-1])
        if steps.size and self.fs:
            self.gaps += int(np.count_nonzero(steps > 1.5 / self.fs))
        self.acc.add_block(t, x, f_stat, f_raw)
        if self.zones:
            self._feed_zones(t, x, f_stat, f_raw)
        if self.window is not None:
            sel = (x >= self.window[0]) & (x < self.window[1])
            fs_w, fr_w = f_stat[sel], f_raw[sel]
        else:
            fs_w, fr_w = f_stat, f_raw
        self.hist.add(fs_w)
        self.spectrum.add(fr_w)
        if self.opt.plots:
            self.env_raw.add(x, f_raw)
            self.env_filt.add(x, f_stat)
            self.zoom_force.add(x, f_raw)

    def in_overlap(self, x: np.ndarray) -> np.ndarray:
        """Whether each track position (m) lies in an overlap of the line."""
        period = self.geometry.get('period')
        xm = np.mod(x, period) if period else x
        inside = np.zeros(x.size, dtype=bool)
        for a, b in self._overlaps:
            inside |= (xm >= a) & (xm <= b)
            if period and b > period:   # an overlap across the period's end
                inside |= xm <= b - period
        return inside

    def _feed_zones(self, t, x, f_stat, f_raw) -> None:
        inside = self.in_overlap(x)
        cuts = np.flatnonzero(np.diff(inside.astype(np.int8))) + 1
        for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [x.size]])):
            zone = 'overlap' if inside[a] else 'open'
            self.zones[zone].add_block(t[a:b], x[a:b], f_stat[a:b], f_raw[a:b],
                                       new_stretch=self._zone_last != zone)
            self._zone_last = zone

    def _resolve_head(self, final: bool) -> None:
        if not self._head_t:
            return
        if self.t0 is None or (self.odo is not None and self.odo.first is None):
            if final:  # nothing to place the panhead on
                self._head_t.clear()
                self._head_z.clear()
            return
        got = self._take(self._head_t, self._head_z, self._ready_until(final))
        if got is None:
            return
        t, z = got
        if self.opt.plots:
            x = self._place(t)
            ok = np.isfinite(z)
            self.env_head.add(x[ok], z[ok])
            self.zoom_head.add(x[ok], z[ok])

    # ------------------------------------------------------------------ output
    def finish(self, *, speed_kmh_for_checks: float | None = None) -> Result:
        """Process what is pending and return the result."""
        if self.n_force == 0:
            raise ValueError('the contact-force topic has no messages')
        if self.odo is not None and self.odo.first is None:
            raise ValueError('the odometry topic has no messages; give --speed')
        self._resolve(final=True)
        rep = self.acc.report(self.opt.filter_hz if self.n_force >= 31 else None)
        speed = speed_kmh_for_checks
        if speed is None:
            speed = self._run_speed(rep)
        checks = quality.limit_checks(rep, speed, self.opt.profile)
        rep.checks = checks
        freqs, psd = self.spectrum.result() if self.spectrum else (np.zeros(0), np.zeros(0))
        f_dom = stream.dominant_frequency(freqs, psd)
        info = self._info(speed, freqs, f_dom)
        plot_data = {}
        if self.opt.plots:
            edges, counts = self.hist.result()
            plot_data = {
                'force': self.env_raw.arrays(), 'force_filtered': self.env_filt.arrays(),
                'head': self.env_head.arrays(), 'zoom_force': self.zoom_force.arrays(),
                'zoom_head': self.zoom_head.arrays(),
                'zoom_range': (self.zoom_force.start, self.zoom_force.end),
                'hist': (edges, counts), 'spectrum': (freqs, psd), 'f_dom': f_dom,
                'window': self.window, 'geometry': self.geometry,
                'filter_hz': self.opt.filter_hz, 'report': rep,
            }
        return Result(rep, checks, info, plot_data)

    def _run_speed(self, rep) -> float | None:
        """Return the speed the checks use (km/h): given, else over the run, else mean."""
        if self.opt.speed_kmh is not None:
            return self.opt.speed_kmh
        if rep.duration and rep.duration > 0 and math.isfinite(rep.duration):
            return 3.6 * rep.distance / rep.duration
        if self._speed_n:
            return 3.6 * self._speed_sum / self._speed_n
        return None

    def _info(self, speed, freqs: np.ndarray, f_dom: float) -> dict:
        """Return the report's ``info``: the record, the spectrum, filter, zones, window."""
        return {
            'speed_kmh': speed,
            'speed_source': 'given' if self.opt.speed_kmh is not None else 'odometry',
            'samples_total': self.n_force,
            'sample_rate_hz': self.fs,
            'time_span_s': [self.first_t, self.last_t],
            'track_span_m': [self.first_x, self.last_x],
            'gaps': self.gaps,
            'repeated_stamps': self.repeats,
            'odometry_samples': self.n_odometry,
            'out_of_order_blocks': self.backward,
            'dominant_frequency_hz': f_dom,
            'spectrum_resolution_hz': float(freqs[1] - freqs[0]) if freqs.size > 1 else None,
            'spectrum_segments': self.spectrum.segments if self.spectrum else 0,
            'filter': (f'{self.opt.filter_hz:g} Hz 4th-order Butterworth, zero-phase '
                       f'(forward-backward), applied block-wise with '
                       f'{self.filter.overlap} samples of overlap')
            if self.opt.filter_hz and self.filter and self.n_force >= 31 else 'none',
            'zones': {z: acc.report(self.opt.filter_hz if self.n_force >= 31 else None
                                    ).as_dict() for z, acc in self.zones.items()},
            'window_source': ('line geometry' if self.opt.window == 'default'
                              and self.window else
                              'whole record' if self.window is None else 'given'),
        }


# ---------------------------------------------------------------------- bags
@dataclass
class Topics:
    """Topic names (panto_ros defaults)."""

    force: str = 'contact_force'
    odometry: str = 'train/odometry'
    head: str = 'panhead/state'
    geometry: str = 'line/geometry'


def analyze_bag(path, options: Options, topics: Topics | None = None, *,
                catenary=None, progress: Callable[[int], None] | None = None,
                total: Callable[[int], None] | None = None) -> Result:
    """Analyse a bag (folder or .mcap) in one streaming pass.

    ``catenary``: a Catenary model whose geometry (supports, droppers, evaluation window)
    stands in for a bag without a line-geometry topic. ``progress(n)`` is called with the
    number of force messages processed; ``total(n)`` once with the expected total.
    """
    from panto_ros.analysis import bagdata as bd
    from panto_ros.bag import BagRecoveryWarning
    topics = topics or Topics()
    reader, notes = bd.open_bag(path)
    with reader, warnings.catch_warnings():
        # Damage found while reading is reported from reader.damage, not as warnings.
        warnings.simplefilter('ignore', BagRecoveryWarning)
        return _analyze_reader(reader, path, notes, options, topics, catenary, progress,
                               total)


class RunCheck:
    """Signs, in the recorded data, that a bag holds more than one run (issue 11).

    One run publishes one latched line geometry, and its contact-force stamps (the
    simulated time) only grow in recorded order, except for re-sends, which repeat a
    stamp and are rare (one per unanswered sample). A second run on the same topics adds
    a second geometry (with another ``run_id`` when the nodes set one), and its stamps
    interleave with the first run's: they go backwards, or repeat as often as they grow.
    """

    #: Share of repeated force stamps above which they are not re-sends.
    REPEAT_SHARE = 0.01

    def __init__(self):
        self.n = 0
        self.backward = 0
        self.repeated = 0
        self.frame_ids: list[str] = []
        self._last: int | None = None

    def add(self, stamp: np.ndarray, frame_id: str = '') -> None:
        """Add a block of force stamps (ns) in recorded order."""
        if stamp.size == 0:
            return
        if frame_id and frame_id not in self.frame_ids:
            self.frame_ids.append(frame_id)
        steps = np.diff(stamp)
        self.backward += int(np.count_nonzero(steps < 0))
        self.repeated += int(np.count_nonzero(steps == 0))
        if self._last is not None:
            self.backward += int(stamp[0] < self._last)
            self.repeated += int(stamp[0] == self._last)
        self._last = int(stamp[-1])
        self.n += stamp.size

    def report(self, geometry_count: int, run_ids: list[str], force_topic: str,
               geometry_topic: str, stamps_used: bool, publishers: int = 1
               ) -> dict[str, Any]:
        """Return the verdict with its reasons.

        ``publishers``: how many publishers of the force topic the recorder saw when it
        subscribed (the offered QoS profiles it recorded, one per publisher).
        """
        reasons = []
        if publishers > 1:
            reasons.append(f'{force_topic} had {publishers} publishers when the recording '
                           f'started (one run has one pantograph)')
        if geometry_count > 1:
            reasons.append(f'{geometry_topic} has {geometry_count} messages (one run '
                           f'publishes one line geometry)')
        if len(run_ids) > 1:
            reasons.append(f'the line geometries carry {len(run_ids)} run ids: '
                           f'{", ".join(run_ids)}')
        if stamps_used and self.backward:
            reasons.append(f'{force_topic} stamps go backwards {self.backward} times in '
                           f'recorded order')
        if stamps_used and self.repeated > max(1, self.REPEAT_SHARE * self.n):
            reasons.append(f'{force_topic} repeats {self.repeated} of {self.n} stamps '
                           f'(re-sends repeat far fewer)')
        if len(self.frame_ids) > 1:
            reasons.append(f'{force_topic} has {len(self.frame_ids)} frame ids: '
                           f'{", ".join(self.frame_ids)}')
        return {'more_than_one_run': bool(reasons), 'reasons': reasons, 'run_ids': run_ids,
                'geometry_messages': geometry_count, 'force_publishers': publishers,
                'force_stamps_backward': self.backward,
                'force_stamps_repeated': self.repeated}


def _analyze_reader(reader, path, notes, options, topics, catenary, progress, total
                    ) -> Result:
    """Run :func:`analyze_bag` on an open reader."""
    from panto_ros.analysis import bagdata as bd
    topics, want, use_odo, has_head = _bag_topics(reader, options, topics)
    geometry = bd.line_geometry(reader, topics.geometry)
    geometry_source = 'bag' if geometry else None
    if geometry is None and catenary is not None:
        geometry = geometry_from_catenary(catenary)
        geometry_source = 'catenary config'
    n_total = reader.topics()[topics.force][1]
    if total:
        total(n_total)
    if n_total == 0:
        raise bd.BagError(f'{reader.path}: topic {topics.force!r} has no messages')
    ana = ForceAnalysis(options, geometry)
    runs = RunCheck()
    clock = _stream_bag(reader, want, topics, ana, runs, progress)
    result = ana.finish()
    run_check, checked, notes = _bag_notes(reader, topics, runs, clock, notes)
    result.info.update({
        'bag': str(path), 'topics': {
            'force': topics.force, 'odometry': topics.odometry if use_odo else None,
            'panhead': topics.head if has_head else None,
            'geometry': geometry_source},
        'time_source': clock.describe(), 'recovered': reader.recovered,
        'integrity': checked, 'runs': run_check, 'warnings': notes})
    result.info.update(bag_verdict(reader, ana, result, use_odo))
    return result


def _bag_topics(reader, options, topics: Topics) -> tuple[Topics, dict, bool, bool]:
    """Find the topics to read as recorded; (names, type per topic, odometry?, panhead?).

    The odometry is needed unless a speed is given; the panhead only for the figures.
    """
    from panto_ros.analysis import bagdata as bd
    names = Topics(force=bd.require(reader, topics.force, bd.WRENCH),
                   odometry=topics.odometry, head=topics.head, geometry=topics.geometry)
    listing = reader.topics()
    use_odo = options.speed_kmh is None
    if use_odo:
        names.odometry = bd.require(reader, topics.odometry, bd.ODOMETRY,
                                    hint=' (give --speed when the bag has no odometry)')
        if listing[names.odometry][1] == 0:
            raise bd.BagError(f'{reader.path}: topic {names.odometry!r} has no messages; '
                              f'give --speed')
    want = {names.force: bd.WRENCH}
    if use_odo:
        want[names.odometry] = bd.ODOMETRY
    head = bd.resolve_topic(reader, topics.head)
    has_head = (head is not None and listing[head][0] == bd.JOINT_STATE
                and options.plots)
    if has_head:
        names.head = head
        want[head] = bd.JOINT_STATE
    return names, want, use_odo, has_head


def _stream_bag(reader, want: dict, topics: Topics, ana: ForceAnalysis, runs: RunCheck,
                progress):
    """Feed the bag's messages to ``ana`` and ``runs`` in time order; return the clock."""
    from panto_ros.analysis import bagdata as bd
    clock = bd.Clock()

    def take(topic, t, cols):
        if topic == topics.force:
            runs.add(cols['stamp'], cols.get('frame_id', ''))
            ana.add_force(t, cols['value'])
            if progress:
                progress(t.size)
        elif topic == topics.odometry:
            ana.add_odometry(t, cols['x'], cols['v'])
        else:
            ana.add_head(t, cols['value'])

    for topic, cols in bd.iter_topics(reader, want):
        for t, block in clock.feed(topic, cols):
            take(topic, t, block)
    for topic, t, block in clock.flush():
        take(topic, t, block)
    return clock


def _bag_notes(reader, topics: Topics, runs: RunCheck, clock, notes: list[str]):
    """Judge the bag's runs and integrity; return (run check, integrity, notes)."""
    from panto_ros.analysis import bagdata as bd
    geo_count, run_ids = bd.geometry_run_ids(reader, topics.geometry)
    run_check = runs.report(geo_count, run_ids, topics.force,
                            bd.resolve_topic(reader, topics.geometry) or topics.geometry,
                            not clock.use_log.get(topics.force, False),
                            len(reader.offered_qos(topics.force)))
    checked = bd.integrity(reader, topics.force)
    if run_check['more_than_one_run']:
        notes = notes + ['the bag may hold more than one run, the figures mix them: '
                         + '; '.join(run_check['reasons'])]
    notes = notes + checked['notes']
    if checked['damaged_regions']:
        lost = checked['messages_lost']
        notes.append(f'data lost: {"an unknown number of" if lost is None else lost} '
                     f'messages in {checked["damaged_chunks"]} damaged chunks '
                     f'(force: {checked["force_messages_lost"]}); the report covers '
                     f'the intact chunks only')
    return run_check, checked, notes


DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'


def force_namespace(force_topic: str) -> str:
    """Return the namespace of a pantograph_sim's ``<ns>/contact_force`` ('' otherwise).

    A run of N pantographs records ``/pantograph_i/contact_force``; the loop figures
    that judge it are those of ``pantograph_i/pantograph_sim``.
    """
    path = force_topic.strip('/')
    head, _, leaf = path.rpartition('/')
    return head if leaf == 'contact_force' else ''


def peer_diagnostics(reader, namespace: str = '') -> dict[str, dict[str, str]]:
    """Return the last values of the loop's peers' statuses in the bag's /diagnostics.

    Keys as in the quality monitor (``verdict.peer_key``): 'loop' (the status of the
    pantograph_sim in ``namespace``) and 'line' (``catenary: line``). One pass over the
    /diagnostics messages only (1 Hz).
    """
    from panto_ros.analysis import bagdata as bd
    from panto_ros.analysis.verdict import peer_key
    topic = bd.resolve_topic(reader, '/diagnostics')
    if topic is None or reader.topics()[topic][0] != DIAGNOSTICS:
        return {}
    dec = reader.decoder(topic)
    out: dict[str, dict[str, str]] = {}
    for _, _, _, data in reader.messages([topic]):
        try:
            msg = dec(data)
        except Exception:  # noqa: BLE001 (one undecodable message: skip it)
            continue
        for st in msg.status:
            key = peer_key(st.name, namespace)
            if key is not None:
                out[key] = {kv.key: kv.value for kv in st.values}
    return out


def bag_verdict(reader, ana: ForceAnalysis, result: Result, use_odo: bool) -> dict:
    """Judge a bag as the quality monitor judges its run (panto_ros.analysis.verdict).

    Reasons: the final loop and line figures recorded on /diagnostics, the unique
    contact_force and odometry stamps in the bag against the steps taken, damaged
    chunks, more than one run, and a recorder that stopped writing (``write_error`` in
    the bag metadata's custom data). A rig run's trip on ``rig/status`` makes the
    verdict 'tripped' (``rig``: the trip and whether the park was measured).
    """
    from panto_ros.analysis import bagdata as bd
    from panto_ros.analysis import verdict
    force_topic = (result.info.get('topics') or {}).get('force') or ''
    peers = peer_diagnostics(reader, force_namespace(force_topic))
    loop, line = peers.get('loop'), peers.get('line')
    reasons, notes = verdict.loop_reasons(loop)
    more, more_notes = verdict.line_reasons(line)
    reasons += more
    notes += more_notes
    if loop and verdict.flag(loop, 'final'):
        from panto_ros.analysis.losses import wire_reasons
        reasons += wire_reasons(loop, line)  # as the monitor judges it
        if use_odo:
            reasons += verdict.sample_reasons(int(verdict.number(loop, 'steps')),
                                              ana.n_force, ana.n_odometry, 'bag')
    elif loop:
        notes.append('the bag has no final loop figures from pantograph_sim: sample '
                     'counts not checked')
    integ = result.info.get('integrity') or {}
    if integ.get('damaged_regions'):
        lost = integ.get('messages_lost')
        reasons.append(f'bag: {"an unknown number of" if lost is None else lost} messages '
                       f'lost in {integ.get("damaged_chunks")} damaged chunks')
    runs = result.info.get('runs') or {}
    if runs.get('more_than_one_run'):
        reasons.append('bag: more than one run: ' + '; '.join(runs['reasons']))
    custom = (getattr(reader, 'metadata', None) or {}).get('custom_data') or {}
    if custom.get('write_error'):
        reasons.append(f'bag: the recorder stopped writing: {custom["write_error"]}')
    rig = verdict.rig_outcome(bd.rig_statuses(reader))
    # A rig run: what rig_bridge found doubtful (its last rig/status) degrades it, as
    # panto run's verdict does from its report.
    reasons += [f'rig_bridge: {r}' for r in (rig or {}).get('degraded_reasons') or []]
    out = verdict.judge(result.checks, result.report.samples, reasons)
    out['notes'] = notes + verdict.scheduling_note(loop, reasons)
    out['run_id'] = str((loop or {}).get('run_id') or custom.get('run_id') or '')
    # A rig run: a trip on rig/status outweighs every other verdict.
    return verdict.apply_rig(out, rig)


def geometry_from_catenary(catenary) -> dict:
    """Line geometry in the ``line/geometry`` JSON form, from a Catenary model."""
    geo = catenary.geometry()
    supports = [float(s) for s in geo.supports]
    spans = [b - a for a, b in zip(supports, supports[1:]) if b > a]
    window = catenary.evaluation_window()
    return {'catenary': getattr(catenary, 'name', ''), 'length': float(catenary.length),
            'supports': supports, 'droppers': [float(d) for d in geo.droppers],
            'sections': [dict(s) for s in geo.sections],
            'span': float(sorted(spans)[len(spans) // 2]) if spans else None,
            'evaluation_window': [float(w) for w in window] if window else None}
