"""Current-collection quality from the contact force, and the standards' limits.

Indices (002_5d83e21e814b2087.txt, section 2; EN 50317/50318 statistics):
- Fm, the mean contact force (eq. 1), and s, its standard deviation with n - 1 (eq. 2);
- the actual max and min, and the statistical max and min Fm +/- 3 s;
- off-line rate = off-line distance / total distance travelled over the evaluated
  section, a sample being off-line when its force is zero (002, section 2.4);
- loss of contact by time (percentage) and as a count of events.

Statistics are taken over an evaluation window of track positions, optionally after a
zero-phase Butterworth low-pass (EN 50318 evaluates at 20 Hz). Off-line detection uses
the unfiltered force: a filter would smear a zero-force interval.

Each sample stands for the distance (and time) travelled since the previous sample, so
the batch and the streaming forms attribute distance identically and agree to rounding.

Limits: EN 50367 mean force for AC lines, Fm <= 0.00097 v^2 + 70 N and
Fm >= 0.00047 v^2 + 60 N (v in km/h); s <= 0.3 Fm; Fm - 3 s > 0 (no predicted loss of
contact); and for the straddle-type monorail the 44-79 N band with the optimum mean
59 +/- 10 N (002_5d83e21e814b2087.txt, section 2.4).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math

import numpy as np

DEFAULT_FILTER_HZ = 20.0


@dataclass
class QualityReport:
    """Quality indices of one evaluated section."""

    fm: float
    s: float
    min: float
    max: float
    stat_max: float
    stat_min: float
    offline_rate: float
    loss_of_contact_percent: float
    loss_events: int
    samples: int
    distance: float
    duration: float
    filter_hz: float | None = None
    window: tuple[float, float] | None = None
    checks: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        """Return the JSON form."""
        out = asdict(self)
        out['window'] = list(self.window) if self.window is not None else None
        return out


def lowpass(force: np.ndarray, fs: float, cutoff: float = DEFAULT_FILTER_HZ,
            order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward, second-order sections)."""
    from scipy.signal import butter, sosfiltfilt
    force = np.asarray(force, dtype=float)
    if not 0 < cutoff < fs / 2:
        raise ValueError(f'filter cut-off {cutoff} Hz must be below Nyquist ({fs / 2} Hz)')
    sos = butter(order, cutoff, btype='low', fs=fs, output='sos')
    return sosfiltfilt(sos, force)


def _empty_report(filter_hz, window) -> QualityReport:
    nan = float('nan')
    return QualityReport(nan, nan, nan, nan, nan, nan, nan, nan, 0, 0, 0.0, 0.0,
                         filter_hz, window)


def compute(force, position, *, time=None, filter_hz: float | None = None,
            fs: float | None = None, window: tuple[float, float] | None = None,
            offline_threshold: float = 0.0, order: int = 4) -> QualityReport:
    """Batch quality report of ``force`` (N) sampled at train ``position`` (m).

    ``time`` (s) weighs the loss-of-contact percentage; without it samples are taken
    as equally spaced in time. ``filter_hz`` applies :func:`lowpass` (``fs`` defaults
    to the sample rate implied by ``time``) to the statistics. ``window`` keeps the
    samples with ``window[0] <= position < window[1]``.
    """
    force = np.asarray(force, dtype=float)
    position = np.asarray(position, dtype=float)
    if force.shape != position.shape or force.ndim != 1:
        raise ValueError('force and position must be 1-D arrays of the same length')
    t = None if time is None else np.asarray(time, dtype=float)
    if t is not None and t.shape != force.shape:
        raise ValueError('time must have the same length as force')
    if force.size and not np.all(np.isfinite(force)):
        bad = int(np.flatnonzero(~np.isfinite(force))[0])
        raise ValueError(f'contact force sample {bad} is not finite ({force[bad]!r})')
    stats_force = force
    if filter_hz is not None and force.size > 30:
        if fs is None:
            if t is None or t.size < 2:
                raise ValueError('filtering needs fs or time')
            fs = (t.size - 1) / (t[-1] - t[0])
        stats_force = lowpass(force, fs, filter_hz, order)
    dx = np.zeros_like(position)
    dx[1:] = np.abs(np.diff(position))
    dt = np.ones_like(force)
    if t is not None:
        dt = np.zeros_like(t)
        dt[1:] = np.diff(t)
    sel = slice(None)
    if window is not None:
        sel = (position >= window[0]) & (position < window[1])
    f = stats_force[sel]
    raw = force[sel]
    n = f.size
    if n == 0:
        return _empty_report(filter_hz, window)
    off = raw <= offline_threshold
    dxs = dx[sel].copy()
    dts = dt[sel].copy()
    # The first evaluated sample starts the section: it covers no distance yet.
    dxs[0] = 0.0
    dts[0] = 0.0 if t is not None else 1.0
    if t is None:
        dts = np.ones(n)
    starts = int(off[0]) + int(np.count_nonzero(off[1:] & ~off[:-1]))
    return _report(f, off, dxs, dts, starts, t is not None, filter_hz, window)


def _report(f, off, dxs, dts, starts: int, timed: bool, filter_hz, window) -> QualityReport:
    """Build the report of the evaluated samples.

    ``f``: their force (filtered or not); ``off``: out of contact; ``dxs``, ``dts``: the
    distance and time each covers; ``starts``: the losses of contact begun among them.
    """
    distance = float(dxs.sum())
    n = f.size
    fm = float(f.mean())
    s = float(f.std(ddof=1)) if n > 1 else 0.0
    return QualityReport(
        fm=fm, s=s, min=float(f.min()), max=float(f.max()),
        stat_max=fm + 3 * s, stat_min=fm - 3 * s,
        offline_rate=float(dxs[off].sum() / distance) if distance > 0 else 0.0,
        loss_of_contact_percent=100.0 * float(dts[off].sum() / dts.sum())
        if dts.sum() > 0 else 0.0,
        loss_events=starts, samples=n, distance=distance,
        duration=float(dts.sum()) if timed else float('nan'),
        filter_hz=filter_hz, window=window)


class StreamingQuality:
    """The same indices in O(1) memory, fed one sample or one block at a time.

    :meth:`add` takes one sample (the quality monitor, at the loop rate); :meth:`add_block`
    takes numpy blocks (bag analysis, millions of samples) and may feed the statistics
    with a filtered force while off-line detection sees the raw one, as :func:`compute`
    does. Welford's update per sample and Chan's merge per block keep the mean and the
    sum of squared deviations exact to rounding, so the result agrees with
    :func:`compute` on the same samples.

    Parameters
    ----------
    window : tuple of float, optional
        Train positions ``(start, end)`` (m): only samples with
        ``start <= position < end`` count; default every sample.
    offline_threshold : float
        Contact force (N) at or below which a sample counts as a loss of contact.

    Attributes
    ----------
    n : int
        Samples counted so far.
    min, max : float
        Extremes of the counted force (N).
    distance, duration : float
        Train distance (m) and time (s) covered by the counted samples.
    offline_distance, offline_duration : float
        The part of them off the wire.
    events : int
        Losses of contact (runs of off-line samples).

    See Also
    --------
    compute : the batch form; :meth:`report` returns the same :class:`QualityReport`.
    """

    def __init__(self, window: tuple[float, float] | None = None,
                 offline_threshold: float = 0.0):
        self.window = window
        self.offline_threshold = offline_threshold
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self.n = 0
        self._mean = 0.0
        self._m2 = 0.0
        self.min = math.inf
        self.max = -math.inf
        self.distance = 0.0
        self.offline_distance = 0.0
        self.duration = 0.0
        self.offline_duration = 0.0
        self.events = 0
        self._last_x = None
        self._last_t = None
        self._last_off = False

    def add(self, force: float, position: float, time: float | None = None) -> None:
        """Add one sample of contact force (N) at train position (m) and time (s)."""
        if not math.isfinite(force):
            raise ValueError(f'contact force {force!r} is not finite')
        if self.window is not None and not (self.window[0] <= position < self.window[1]):
            return
        off = force <= self.offline_threshold
        if self.n == 0:
            dx = 0.0
            dt = 0.0
            self.events += int(off)
        else:
            dx = abs(position - self._last_x)
            dt = (time - self._last_t) if (time is not None and self._last_t is not None) \
                else 1.0
            if off and not self._last_off:
                self.events += 1
        if time is None and self.n == 0:
            dt = 1.0
        self.n += 1
        delta = force - self._mean
        self._mean += delta / self.n
        self._m2 += delta * (force - self._mean)
        if force < self.min:
            self.min = force
        if force > self.max:
            self.max = force
        self.distance += dx
        self.duration += dt
        if off:
            self.offline_distance += dx
            self.offline_duration += dt
        self._last_x = position
        self._last_t = time
        self._last_off = off

    def add_block(self, t, x, f_stat, f_raw=None, new_stretch: bool = False) -> None:
        """Add a block: times (s, or None), positions (m), force for the statistics (N).

        ``f_raw`` (default ``f_stat``) is the unfiltered force that decides off-line.
        ``new_stretch``: the block does not follow the samples counted so far (a zone
        re-entered, e.g. the next overlap): its first sample covers no distance or
        time and starts a loss of contact if off, as :func:`compute_masked` counts.
        """
        x = np.asarray(x, dtype=float)
        f_stat = np.asarray(f_stat, dtype=float)
        f_raw = f_stat if f_raw is None else np.asarray(f_raw, dtype=float)
        timed = t is not None
        t = np.asarray(t, dtype=float) if timed else None
        if x.size == 0:
            return
        if not np.all(np.isfinite(f_raw)):
            bad = int(np.flatnonzero(~np.isfinite(f_raw))[0])
            where = f' at t = {t[bad]:.6f} s' if timed else f' (sample {bad} of the block)'
            raise ValueError(f'contact force {f_raw[bad]!r} is not finite{where}')
        if self.window is not None:
            sel = (x >= self.window[0]) & (x < self.window[1])
            if not sel.any():
                return
            x, f_stat, f_raw = x[sel], f_stat[sel], f_raw[sel]
            t = t[sel] if timed else None
        first = self.n == 0 or new_stretch
        dx = np.abs(np.diff(x, prepend=x[0] if first else self._last_x))
        if timed:
            dt = np.diff(t, prepend=t[0] if first or self._last_t is None else self._last_t)
        else:
            dt = np.ones_like(x)
        off = f_raw <= self.offline_threshold
        # A loss of contact starts where a sample is off and the previous evaluated one
        # was not; the first evaluated sample starts one if it is off.
        prev_off = np.concatenate([[False if first else self._last_off], off[:-1]])
        self.events += int(np.count_nonzero(off & ~prev_off))
        nb = f_stat.size
        mb = float(f_stat.mean())
        m2b = float(np.square(f_stat - mb).sum())
        n = self.n + nb
        delta = mb - self._mean
        self._m2 += m2b + delta * delta * self.n * nb / n
        self._mean += delta * nb / n
        self.n = n
        self.min = min(self.min, float(f_stat.min()))
        self.max = max(self.max, float(f_stat.max()))
        self.distance += float(dx.sum())
        self.offline_distance += float(dx[off].sum())
        self.duration += float(dt.sum())
        self.offline_duration += float(dt[off].sum())
        self._last_x = float(x[-1])
        self._last_t = float(t[-1]) if timed else None
        self._last_off = bool(off[-1])

    @property
    def fm(self) -> float:
        """Mean contact force (N)."""
        return self._mean if self.n else float('nan')

    @property
    def s(self) -> float:
        """Standard deviation with n - 1 (N)."""
        return math.sqrt(self._m2 / (self.n - 1)) if self.n > 1 else 0.0

    def report(self, filter_hz: float | None = None) -> QualityReport:
        """Return the indices of the samples counted so far.

        Parameters
        ----------
        filter_hz : float, optional
            The low-pass cut-off (Hz) the caller applied to the force, recorded in the
            report; this class filters nothing itself.

        Returns
        -------
        QualityReport
            Fm, s, extremes, statistical extremes ``Fm +/- 3 s``, loss of contact; an
            empty report (NaN figures, zero samples) before any sample.
        """
        if self.n == 0:
            return _empty_report(filter_hz, self.window)
        fm, s = self.fm, self.s
        timed = self._last_t is not None
        return QualityReport(
            fm=fm, s=s, min=self.min, max=self.max, stat_max=fm + 3 * s,
            stat_min=fm - 3 * s,
            offline_rate=self.offline_distance / self.distance if self.distance > 0 else 0.0,
            loss_of_contact_percent=100.0 * self.offline_duration / self.duration
            if self.duration > 0 else 0.0,
            loss_events=self.events, samples=self.n, distance=self.distance,
            duration=self.duration if timed else float('nan'), filter_hz=filter_hz,
            window=self.window)


class SlidingQuality:
    """Fm and s over the last ``length`` metres of track (default: one span).

    Keeps the samples inside the window (bounded by the window length and the sample
    spacing), with running sums for an O(1) update.
    """

    def __init__(self, length: float):
        from collections import deque
        if not length > 0:
            raise ValueError(f'window length must be > 0, got {length!r}')
        self.length = float(length)
        self._buf = deque()
        self._sum = 0.0
        self._sum2 = 0.0
        self._shift = None

    def add(self, force: float, position: float) -> None:
        """Add a sample and drop those older than the window."""
        if self._shift is None:
            self._shift = force  # shifted sums keep the variance well conditioned
        d = force - self._shift
        self._buf.append((position, force, d))
        self._sum += d
        self._sum2 += d * d
        while self._buf and position - self._buf[0][0] > self.length:
            _, _, old = self._buf.popleft()
            self._sum -= old
            self._sum2 -= old * old

    @property
    def n(self) -> int:
        """Samples in the window."""
        return len(self._buf)

    def stats(self) -> tuple[float, float, float, float]:
        """Return Fm, s, min and max over the window."""
        n = len(self._buf)
        if n == 0:
            return (float('nan'),) * 4
        mean = self._shift + self._sum / n
        var = max(0.0, (self._sum2 - self._sum ** 2 / n) / (n - 1)) if n > 1 else 0.0
        forces = [b[1] for b in self._buf]
        return mean, math.sqrt(var), min(forces), max(forces)


def en50367_mean_limits(speed_kmh: float) -> tuple[float, float]:
    """EN 50367 AC target range of the mean contact force at ``speed_kmh`` (N)."""
    v2 = speed_kmh ** 2
    return 0.00047 * v2 + 60.0, 0.00097 * v2 + 70.0


def limit_checks(report: QualityReport, speed_kmh: float | None,
                 profile: str = 'en50367') -> list[dict]:
    """Check ``report`` against the limits of ``profile`` ('en50367' or 'monorail')."""
    checks = []

    def add(name, text, value, limit, passed):
        checks.append({'name': name, 'description': text, 'value': value, 'limit': limit,
                       'passed': bool(passed)})

    if report.samples == 0:
        return checks
    if profile == 'en50367':
        if speed_kmh is not None:
            lo, hi = en50367_mean_limits(speed_kmh)
            add('fm_max', f'EN 50367: Fm <= 0.00097 v^2 + 70 = {hi:.1f} N at {speed_kmh:.0f} '
                'km/h', report.fm, hi, report.fm <= hi)
            add('fm_min', f'EN 50367: Fm >= 0.00047 v^2 + 60 = {lo:.1f} N at {speed_kmh:.0f} '
                'km/h', report.fm, lo, report.fm >= lo)
        add('s_max', 'EN 50367: s <= 0.3 Fm', report.s, 0.3 * report.fm,
            report.s <= 0.3 * report.fm)
        add('stat_min', 'EN 50367: Fm - 3 s > 0', report.stat_min, 0.0, report.stat_min > 0)
    elif profile == 'monorail':
        add('band_min', '002 monorail: min >= 44 N', report.min, 44.0, report.min >= 44.0)
        add('band_max', '002 monorail: max <= 79 N', report.max, 79.0, report.max <= 79.0)
        add('fm_optimum', '002 monorail: Fm in 59 +/- 10 N', report.fm, [49.0, 69.0],
            49.0 <= report.fm <= 69.0)
    else:
        raise ValueError(f'unknown limit profile {profile!r}; known: en50367, monorail')
    return checks


def compute_masked(force, position, mask, *, time=None, filter_hz: float | None = None,
                   fs: float | None = None, offline_threshold: float = 0.0,
                   order: int = 4) -> QualityReport:
    """Quality report over the samples where ``mask`` holds (e.g. the overlap spans).

    As :func:`compute`, with the low-pass applied to the whole series first, and the
    selected samples in several stretches: each stretch's first sample covers no
    distance or time, and a loss of contact continuing across a gap counts again.
    """
    force = np.asarray(force, dtype=float)
    position = np.asarray(position, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if not force.shape == position.shape == mask.shape or force.ndim != 1:
        raise ValueError('force, position and mask must be 1-D arrays of the same length')
    stats_force = force
    if filter_hz is not None and force.size > 30:
        if fs is None:
            t = np.asarray(time, dtype=float)
            fs = (t.size - 1) / (t[-1] - t[0])
        stats_force = lowpass(force, fs, filter_hz, order)
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return _empty_report(filter_hz, None)
    first = np.ones(idx.size, dtype=bool)
    first[1:] = np.diff(idx) > 1
    dx = np.zeros(force.size)
    dx[1:] = np.abs(np.diff(position))
    dxs = np.where(first, 0.0, dx[idx])
    if time is not None:
        t = np.asarray(time, dtype=float)
        dtt = np.zeros(force.size)
        dtt[1:] = np.diff(t)
        dts = np.where(first, 0.0, dtt[idx])
    else:
        dts = np.where(first, 0.0, 1.0)
    f = stats_force[idx]
    off = force[idx] <= offline_threshold
    starts = int(np.count_nonzero(off & (first | np.concatenate([[True], ~off[:-1]]))))
    return _report(f, off, dxs, dts, starts, time is not None, filter_hz, None)


def overlap_zones(force, position, overlaps, *, time=None, filter_hz: float | None = None,
                  fs: float | None = None, window: tuple[float, float] | None = None
                  ) -> dict[str, QualityReport]:
    """Return the quality reports inside the overlaps and over the open spans.

    ``overlaps``: [(start, end), ...] track positions (m); only samples inside
    ``window`` (``window[0] <= x < window[1]``) count, as in :func:`compute`.
    """
    x = np.asarray(position, dtype=float)
    inwin = np.ones(x.size, dtype=bool) if window is None else (
        (x >= window[0]) & (x < window[1]))
    inside = np.zeros(x.size, dtype=bool)
    for a, b in overlaps:
        inside |= (x >= a) & (x <= b)
    out = {}
    for name, m in (('overlap', inside & inwin), ('open', ~inside & inwin)):
        out[name] = compute_masked(force, x, m, time=time, filter_hz=filter_hz, fs=fs)
    return out
