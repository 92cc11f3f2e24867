"""Watch the bridge's models while the loop runs: the actuator's and the pantograph's.

The compensation inverts an actuator model (delay, natural frequency) and, with the
``model`` predictor, predicts the force with a pantograph model. Either one off by a
little moves the run's statistics with nothing tripping (told 2 ms / 65 Hz for 3 ms /
55 Hz: s -17 %, issue 22), so both are checked against the measurement while the loop runs:

- :class:`ActuatorWatch`: the sampled actuator model of :mod:`.identify` (an IIR
  filter of the commands sent, its coefficients in closed form here) runs sample by
  sample at the present estimate of delay and natural frequency; every ``every``
  seconds one Gauss-Newton step against the measured segment moves the estimate (the
  damping is held at the configured value). A few microseconds per sample.
- :class:`PantographWatch`: the measured contact force minus the pantograph model's
  (:class:`.compensation.PantographPredictor`'s ``error``), both low-passed at 20 Hz
  as EN 50318 judges the force, as an rms against the force's standard deviation.

:func:`report` turns the estimates into degraded reasons, with the amounts, beyond
the bounds found by the sensitivity study of docs/rig.md ("Watching the models").
Pure code: the caller passes sample stamps.
"""

from __future__ import annotations

from collections import deque
import math
from statistics import median

import numpy as np

# The bounds: the sensitivity study of docs/rig.md ("Watching the models",
# bench/bench_watch.py: simple, 250 km/h, 'model' predictor, a 3 ms / 55 Hz rig).
#: s, a delay error beyond this degrades the run: 0.1 ms moved s by 0.1 % at most,
#: 0.15 ms already by 10-13 % (the bridge's actuator models resolve the delay to their
#: quarter-sample sub-step, so an error past 0.125 ms acts as a whole 0.25 ms)
DELAY_BOUND = 0.1e-3
#: 1, a natural-frequency error (estimate against the configured) beyond this: 2 %
#: moved the truth's s by 1.0 % and the reported s by 1.7 %, 3 % the reported by 2.6 %
NATURAL_BOUND = 0.02
#: 1, the pantograph model's force error (rms, 20 Hz) against the force's s beyond
#: this: up to 69 % (head mass +30 %, head stiffness -30 %, frame damping x2 at once)
#: s moved by 0.1 % at most; at 294 % (head mass -30 %) the loop chattered (s +81 %).
#: Half of that 69 %, since issue 22's realtime rig went unstable on a combination
#: that reads 66 % here.
PANTOGRAPH_BOUND = 0.35
#: 1, the share of the loop's commands that missed the rig's tick they were meant for
#: (the command echo's count, CommandLatency) beyond this degrades the run: the batch
#: loop with a share p of the commands a tick late (bench/bench_command_lateness.py,
#: the virtual rig, simple, 250 km/h) moved the reported s against the truth by +0.5 /
#: +0.9 / +1.5 / +3.0 % at p = 10 / 20 / 35 / 50 % (the truth against the pure
#: simulation by -0.2 to -1.0 %); late in runs of 10 ticks, +0.4 / +0.9 / +1.5 / +2.0 %
#: at 8 / 21 / 34 / 52 %. The bound is where the reported s moves by 2 %.
LATE_BOUND = 0.4
#: The largest command lag (ticks) the bridge adopts from the echo (adapt_lag): a
#: computer answering later than that is too slow for the loop, and its lateness judged.
LAG_MAX = 3
#: the late share is judged over at least this many commands (a second of the loop)
LATE_MIN_COMMANDS = 1000
#: s, the loop must have run this long before a model is judged (a full window)
JUDGE_AFTER = 3.0
#: the fits' scatter is measured over at least this many of the newest estimates
SCATTER_FITS = 3
#: Hz, the low-pass of the pantograph check (EN 50318's evaluation filter)
FILTER_HZ = 20.0
#: s, the start of each window that only settles the model's initial state
SKIP = 0.05


def taps(dt: float, delay: float, natural_hz: float, damping: float):
    """Return (d, b1, b2, b3, tr, det): the sampled delay + second-order response.

    The response to a command held over each sample (x_n applied from sample n on) is
    ``y_n = b1 x_(n-d-1) + b2 x_(n-d-2) + b3 x_(n-d-3) + tr y_(n-1) - det y_(n-2)``:
    the modified z-transform of :func:`.identify.response`, with the zero-order-hold
    integrals in closed form for an underdamped response (no matrix exponential).
    """
    w = 2.0 * math.pi * natural_hz
    zeta = damping
    d = int(math.floor(delay / dt + 1e-9))
    frac = delay / dt - d
    if not (w > 0 and 0 < zeta < 1):
        from panto_ros.physics.rig.identify import _gammas
        phi, ga, gb = (m.tolist() for m in _gammas(w, zeta, dt, frac))
    else:
        wd = w * math.sqrt(1.0 - zeta * zeta)
        sg = zeta * w

        def phi_of(h):
            e = math.exp(-sg * h)
            c, s = math.cos(wd * h), math.sin(wd * h)
            return ((e * (c + sg / wd * s), e * s / wd),
                    (-w * w * e * s / wd, e * (c - sg / wd * s)))
        phi = phi_of(dt)
        pb = phi_of((1.0 - frac) * dt)
        pf = phi_of(frac * dt)
        # The held step's integral: Gamma(h) = (I - Phi(h)) [1, 0] (unit DC gain).
        gb = (1.0 - pb[0][0], -pb[1][0])
        gf = (1.0 - pf[0][0], -pf[1][0])
        ga = (pb[0][0] * gf[0] + pb[0][1] * gf[1], pb[1][0] * gf[0] + pb[1][1] * gf[1])
    tr = phi[0][0] + phi[1][1]
    det = phi[0][0] * phi[1][1] - phi[0][1] * phi[1][0]
    cb = phi[0][1] * gb[1] - phi[1][1] * gb[0]
    ca = phi[0][1] * ga[1] - phi[1][1] * ga[0]
    return d, gb[0], cb + ga[0], ca, tr, det


def response(u: np.ndarray, dt: float, delay: float, natural_hz: float,
             damping: float) -> np.ndarray:
    """Return the sampled position response to the held command ``u`` (from rest at u[0])."""
    from scipy.signal import lfilter
    d, b1, b2, b3, tr, det = taps(dt, delay, natural_hz, damping)
    b = np.zeros(d + 4)
    b[d + 1:d + 4] = (b1, b2, b3)
    u = np.asarray(u, dtype=float)
    return u[0] + lfilter(b, [1.0, -tr, det], u - u[0])


class _Filter:
    """One sampled actuator model run sample by sample (see :func:`taps`)."""

    __slots__ = ('d', 'b1', 'b2', 'b3', 'tr', 'det', 'y1', 'y2')

    def __init__(self):
        self.y1 = self.y2 = 0.0

    def set(self, dt, delay, natural_hz, damping) -> None:
        self.d, self.b1, self.b2, self.b3, self.tr, self.det = taps(dt, delay, natural_hz,
                                                                    damping)

    def step(self, h: list) -> float:
        d = self.d
        y = (self.b1 * h[-1 - d] + self.b2 * h[-2 - d] + self.b3 * h[-3 - d]
             + self.tr * self.y1 - self.det * self.y2)
        self.y2, self.y1 = self.y1, y
        return y


class ActuatorWatch:
    """Online fit of the actuator's delay and natural frequency to the loop's record.

    A recursive Gauss-Newton fit (a prediction-error method, Ljung, "System
    Identification", 2nd ed., 1999, ch. 11): the sampled model at the present estimate
    and at two small perturbations of it (delay, natural frequency) run on the commands
    sent, sample by sample; their differences are the residual's sensitivities. Each
    block of ``every`` seconds sums the normal equations of the residual (the model
    minus the measured segment) and ends with one Gauss-Newton step of the estimate.
    The damping is held at the configured value. Cost per sample: a few microseconds,
    no batch (a fit over a stored window took 0.7 ms at once, a missed tick in
    realtime).
    """

    #: Longest delay the fit can reach, in samples (the command history it keeps).
    MAX_DELAY_SAMPLES = 100

    def __init__(self, actuator, dt: float, *, every: float = 0.5):
        self.model = actuator  # the configured ActuatorModel
        self.dt = float(dt)
        self.every = max(1, int(round(every / self.dt)))
        self.skip = int(round(SKIP / self.dt))
        self._f = [_Filter() for _ in range(4)]  # estimate, +delay, +natural, configured
        self.reset()

    def reset(self) -> None:
        """Forget the record (the loop closes again); start from the configured model."""
        m = self.model
        self._cmds: list[tuple[float, float]] = []
        self._prev_t = None
        self._u0 = None
        self._h: list[float] = []
        self.delay = float(m.delay)
        self.natural_hz = float(m.natural_hz)
        self._f[3].set(self.dt, m.delay, m.natural_hz, m.damping)
        for f in self._f:
            f.y1 = f.y2 = 0.0
        self._retune()
        self.fits = 0
        self.samples = 0
        self._n = 0  # samples in the present block
        self._sums = (0.0,) * 9
        self.rms_error = None  # m, the configured model's residual over the last block
        self.rms_fit = None  # m, the estimate's residual over the last block
        self.rms_motion = None  # m, the segment's motion about its mean over it
        self.history: list[tuple[float, float, float]] = []  # (t, delay, natural_hz)

    def _restart(self) -> None:
        """Start the models again from rest after a long gap (keep the estimate)."""
        self._u0 = None
        self._h = []
        for f in self._f:
            f.y1 = f.y2 = 0.0
        self._n = 0
        self._sums = (0.0,) * 9

    def _retune(self) -> None:
        m, dt = self.model, self.dt
        self._dtau = 0.05 * dt
        self._dfn = 0.005 * m.natural_hz
        self._f[0].set(dt, self.delay, self.natural_hz, m.damping)
        self._f[1].set(dt, self.delay + self._dtau, self.natural_hz, m.damping)
        self._f[2].set(dt, self.delay, self.natural_hz + self._dfn, m.damping)

    def command(self, at: float, u: float) -> None:
        """Note the command ``u`` in effect at the rig from time ``at``."""
        self._cmds.append((at, u))

    def _in_effect(self, at: float) -> float | None:
        """Return the command in effect at the rig at ``at`` (None: none sent by then)."""
        cmds = self._cmds
        i = len(cmds) - 1
        while i > 0 and cmds[i][0] > at + 1e-9:
            i -= 1
        if i < 0 or cmds[i][0] > at + 1e-9:
            return None
        if i > 0:
            del cmds[:i]  # the samples come in time order: older ones are done with
        return cmds[0][1]

    def sample(self, t: float, z: float) -> bool:
        """Take the measured segment ``z`` at ``t``; return whether the estimate moved."""
        tp = self._prev_t
        if tp is not None and t < tp + 0.5 * self.dt:
            return False  # a repeated sample: the model has taken its period already
        self._prev_t = t
        if tp is None:
            return False
        # The models run over every period since the previous sample, each under the
        # command in effect from its start (a sample the rig skipped leaves the model
        # running open loop, as it does anyway), and compare at this one.
        periods = int(round((t - tp) / self.dt))
        if periods > self.MAX_DELAY_SAMPLES:
            self._restart()
            return False
        h = self._h
        f0, f1, f2, fc = self._f
        for j in range(periods):
            u = self._in_effect(tp + j * self.dt)
            if u is None:
                return False
            if self._u0 is None:
                # At rest on the first command: the history before it is that command.
                self._u0 = u
                h.extend([0.0] * (self.MAX_DELAY_SAMPLES + 4))
            h.append(u - self._u0)
            if len(h) > 2 * (self.MAX_DELAY_SAMPLES + 4):
                del h[:self.MAX_DELAY_SAMPLES + 4]
            y0 = f0.step(h)
            y1 = f1.step(h)
            y2 = f2.step(h)
            yc = fc.step(h)
        self.samples += 1
        self._n += 1
        if self._n <= self.skip:
            return False  # the models' state settles after a new estimate
        zz = z - self._u0
        r = y0 - zz
        j1 = (y1 - y0) / self._dtau
        j2 = (y2 - y0) / self._dfn
        rc = yc - zz
        s0, s1, s2, s3, s4, s5, s6, s7, s8 = self._sums
        self._sums = (s0 + j1 * j1, s1 + j1 * j2, s2 + j2 * j2, s3 + j1 * r, s4 + j2 * r,
                      s5 + r * r, s6 + rc * rc, s7 + zz, s8 + zz * zz)
        if self._n < self.every:
            return False
        self._step(t)
        return True

    def _step(self, t: float) -> None:
        """One Gauss-Newton step from the block's normal equations; start a new block."""
        a11, a12, a22, g1, g2, rr, cc, sz, szz = self._sums
        n = self._n - self.skip
        self.rms_fit = math.sqrt(rr / n)
        self.rms_error = math.sqrt(cc / n)
        self.rms_motion = math.sqrt(max(0.0, szz / n - (sz / n) ** 2))
        # Levenberg's damping keeps a poorly excited block (the segment at rest) still.
        a11 *= 1.0 + 1e-3
        a22 *= 1.0 + 1e-3
        det = a11 * a22 - a12 * a12
        if det > 0 and self.rms_motion > 1e-6:
            m, dt = self.model, self.dt
            s1 = -(a22 * g1 - a12 * g2) / det
            s2 = -(a11 * g2 - a12 * g1) / det
            s1 = max(-0.5 * dt, min(0.5 * dt, s1))
            s2 = max(-0.1 * self.natural_hz, min(0.1 * self.natural_hz, s2))
            self.delay = max(0.0, min((self.MAX_DELAY_SAMPLES - 1) * dt, self.delay + s1))
            self.natural_hz = max(0.2 * m.natural_hz, min(5.0 * m.natural_hz,
                                                          self.natural_hz + s2))
            self._retune()
        self.fits += 1
        self.history.append((t, self.delay, self.natural_hz))
        self._n = 0
        self._sums = (0.0,) * 9

    def as_dict(self) -> dict:
        """Return the estimate against the configured model (JSON-ready).

        The errors are the rig config's: configured minus estimated delay, configured
        over estimated natural frequency, less one.
        """
        m = self.model
        return {'fits': self.fits,
                'delay_ms': self.delay * 1e3, 'configured_delay_ms': m.delay * 1e3,
                'delay_error_ms': (m.delay - self.delay) * 1e3,
                'natural_hz': self.natural_hz, 'configured_natural_hz': m.natural_hz,
                'natural_error': m.natural_hz / self.natural_hz - 1.0,
                'rms_error_mm': None if self.rms_error is None else self.rms_error * 1e3,
                'rms_fit_mm': None if self.rms_fit is None else self.rms_fit * 1e3,
                'rms_motion_mm': None if self.rms_motion is None else self.rms_motion * 1e3}


class CommandLatency:
    """How late the loop's commands acted at the rig, from its command echo.

    The rig echoes with each state the command it applied over the period that state
    ends (common.py, the rig hardware side: the joint ``<joint>/command``); a command
    sent to answer sample k and applied over the period from tick j on has a latency
    of ``j - k`` ticks: ``lag`` (the bridge's ``command_lag``: 1 in realtime, the
    rig's next tick) when in time. The echo is matched to the sends by its value
    (the float sent, bit for bit); sends it skips were superseded (a newer command
    arrived before the tick they missed) and count as late. Pure code: the caller
    passes the stamps (s).
    """

    #: Sends kept waiting for their echo (a bound: older ones are lost).
    PENDING = 256

    def __init__(self, dt: float, lag: int, adapting: bool = False):
        self.dt = float(dt)
        self.lag = int(lag)
        self.adapting = bool(adapting)  # the bridge adopts the measured lag (adopt)
        self.reset()

    def adopt(self, lag: int, t: float) -> None:
        """Note that the compensation counts on ``lag`` ticks from ``t`` on: the new on-time."""
        self.changes.append({'t_s': float(t), 'from_ticks': self.lag, 'to_ticks': int(lag)})
        self.lag = int(lag)

    def reset(self) -> None:
        """Forget the record (the loop closes again)."""
        self._pending: deque = deque()
        self._last = None
        self.hist: dict[int, int] = {}  # latency in ticks -> commands applied so late
        self._block: dict[int, int] = {}  # the same since the last block_median
        self.changes: list[dict] = []  # the lags adopted (adopt)
        self.applied = 0
        self.superseded = 0
        self.unmatched = 0  # echoes of no command sent in the loop (before it, or lost)
        self.lost = 0  # sends no echo ever showed within PENDING sends

    def sent(self, t_sample: float, u: float) -> None:
        """Note the command ``u`` sent to answer the sample stamped ``t_sample``."""
        p = self._pending
        p.append((int(round(t_sample / self.dt)), u))
        if len(p) > self.PENDING:
            p.popleft()
            self.lost += 1

    def echo(self, t: float, u: float) -> None:
        """Take the echo of the state stamped ``t``: ``u`` was applied from t - dt on."""
        p = self._pending
        if u == self._last:
            # Held over another period, or the same value sent again and applied: the
            # same either way (a lockstep run whose line starts at rest sends some).
            if p and p[0][1] == u:
                self._applied_at(p.popleft()[0], t)
            return
        self._last = u
        i = next((i for i, (_, sent) in enumerate(p) if sent == u), None)
        if i is None:
            self.unmatched += 1
            return
        for _ in range(i):
            p.popleft()
        self.superseded += i
        self._applied_at(p.popleft()[0], t)

    def _applied_at(self, k: int, t: float) -> None:
        lat = int(round(t / self.dt)) - 1 - k
        self.hist[lat] = self.hist.get(lat, 0) + 1
        self._block[lat] = self._block.get(lat, 0) + 1
        self.applied += 1

    def block_median(self, n: int) -> int | None:
        """Return the median latency (ticks) of the commands applied since the last block.

        None until ``n`` commands were applied since then; the block then starts anew.
        """
        block = self._block
        if sum(block.values()) < n:
            return None
        self._block = {}
        return _quantile(block, 0.5)

    def _quantile(self, q: float) -> int | None:
        return _quantile(self.hist, q)

    @property
    def late(self) -> int:
        """Commands that missed the tick they were meant for (applied later, or never)."""
        return self.superseded + sum(n for lat, n in self.hist.items() if lat > self.lag)

    @property
    def late_fraction(self) -> float | None:
        """The share of the commands judged (applied or superseded) that were late."""
        total = self.applied + self.superseded
        return self.late / total if total else None

    def as_dict(self) -> dict:
        """Return the figures (JSON-ready): ticks, and ms at the rig's period."""
        p50, p99 = self._quantile(0.5), self._quantile(0.99)
        mx = max(self.hist) if self.hist else None

        def ms(x):
            return None if x is None else x * self.dt * 1e3
        return {'commands': self.applied + self.superseded, 'applied': self.applied,
                'superseded': self.superseded, 'unmatched_echoes': self.unmatched,
                'lost': self.lost, 'on_time_ticks': self.lag, 'late': self.late,
                'late_fraction': self.late_fraction,
                'p50_ticks': p50, 'p99_ticks': p99, 'max_ticks': mx,
                'p50_ms': ms(p50), 'p99_ms': ms(p99), 'max_ms': ms(mx),
                'ticks': {str(k): v for k, v in sorted(self.hist.items())},
                'adapting': self.adapting, 'lag_changes': list(self.changes)}


def _quantile(hist: dict[int, int], q: float) -> int | None:
    """Return the ``q`` quantile of a histogram {ticks: commands} (None: empty)."""
    n = sum(hist.values())
    if not n:
        return None
    seen = 0
    for lat in sorted(hist):
        seen += hist[lat]
        if seen >= q * n:
            return lat
    return max(hist)


class PantographWatch:
    """The pantograph model's force error against the measured force, at 20 Hz."""

    def __init__(self, dt: float, filter_hz: float = FILTER_HZ):
        self.dt = float(dt)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * filter_hz * float(dt))
        self.reset()

    def reset(self) -> None:
        """Forget the record."""
        self._e = None
        self._f = None
        self.samples = 0
        self._se = self._sf = self._sff = 0.0

    def sample(self, error: float, force: float) -> None:
        """Take the model's error (measured minus predicted, N) and the measured force."""
        a = self.alpha
        if self._e is None:
            self._e, self._f = error, force
        else:
            self._e += a * (error - self._e)
            self._f += a * (force - self._f)
        self.samples += 1
        e, f = self._e, self._f
        self._se += e * e
        self._sf += f
        self._sff += f * f

    @property
    def rms_error(self) -> float | None:
        """N, rms of the model's low-passed force error."""
        return math.sqrt(self._se / self.samples) if self.samples else None

    @property
    def force_std(self) -> float | None:
        """N, standard deviation of the low-passed measured force (its s)."""
        if not self.samples:
            return None
        m = self._sf / self.samples
        return math.sqrt(max(0.0, self._sff / self.samples - m * m))

    @property
    def relative(self) -> float | None:
        """The rms error against the force's s."""
        s = self.force_std
        return self.rms_error / s if s else None

    def as_dict(self) -> dict:
        """Return the figures (JSON-ready)."""
        return {'samples': self.samples, 'seconds': self.samples * self.dt,
                'rms_error_n': self.rms_error,
                'force_s_n': self.force_std, 'relative_error': self.relative}


def _scatter(values) -> float:
    """Return the spread of ``values``: 1.4826 median absolute deviations (a robust s)."""
    m = median(values)
    return 1.4826 * median([abs(v - m) for v in values]) if len(values) > 1 else 0.0


def _judge(reasons: list, notes: list, err: float, scatter: float, bound: float,
           wrong: str, unchecked: str) -> None:
    """Degrade past the bound by more than the fits' scatter; note an unchecked model.

    The model is shown wrong when its error exceeds the bound by more than the fits'
    own scatter, and shown right when the error and the scatter together stay inside
    it. In between it could not be checked to the precision the bound needs: a note
    with the amounts, not a degraded run.
    """
    if abs(err) > bound + scatter:
        reasons.append(wrong)
    elif abs(err) + scatter > bound:
        notes.append(unchecked)


def report(actuator: ActuatorWatch, pantograph: PantographWatch | None,
           closed_at: float | None, now: float | None, *,
           latency: CommandLatency | None = None, sends_timed: bool = False) -> dict:
    """Return the watch's figures, the degraded reasons and the notes, with the amounts.

    ``closed_at`` and ``now``: the stamps of the samples the loop closed at and of the
    newest (s). The actuator is judged on the median of its estimates made JUDGE_AFTER
    or more after the loop closed (the first start from the configured model and
    converge over a few seconds), against the bound widened by the scatter of those
    fits (of the newest SCATTER_FITS while fewer are judged): on virtual_rig in batch
    the fits are exact, while in realtime the commands that miss the rig's next tick
    (a third of them on a 2-core host at load 2-3, issue 22) scatter them by 0.15-0.6
    ms and 3-12 % from block to block, more than the bounds, on an actuator exactly
    as configured. The pantograph is judged on its error over the loop. The result is
    JSON-ready.

    ``latency``: the commands' latency from the rig's command echo, whose commands
    the actuator watch then ran on (exact timing: ``command_timing`` 'echo'); beyond
    LATE_BOUND late commands degrade the run, as this computer's lateness. Without it
    the timing is the sends' (``command_timing`` 'sends'); ``sends_timed``: a
    realtime bridge's, whose commands may miss the rig's tick unseen, which a note
    says with the fits' scatter as the timing's uncertainty.
    """
    act = actuator.as_dict()
    running = 0.0 if closed_at is None or now is None else now - closed_at
    reasons, notes = [], []
    act['command_timing'] = 'echo' if latency is not None else 'sends'
    _judge_actuator(actuator, closed_at, act, reasons, notes, sends_timed)
    lat = latency.as_dict() if latency is not None else None
    late = _judge_lateness(lat, running, reasons)
    pan = pantograph.as_dict() if pantograph is not None else None
    _judge_pantograph(pan, running, late, reasons, notes)
    return {'actuator': act, 'pantograph': pan, 'running_s': running,
            'command_latency': lat,
            'bounds': {'delay_ms': DELAY_BOUND * 1e3, 'natural': NATURAL_BOUND,
                       'pantograph': PANTOGRAPH_BOUND, 'late': LATE_BOUND,
                       'judge_after_s': JUDGE_AFTER},
            'degraded_reasons': reasons, 'notes': notes}


def _judge_actuator(actuator: ActuatorWatch, closed_at: float | None, act: dict,
                    reasons: list, notes: list, sends_timed: bool) -> None:
    """Judge the actuator's median fits against the rig config (see :func:`report`)."""
    history = actuator.history
    judged = [(d, f) for t, d, f in history
              if closed_at is not None and t - closed_at >= JUDGE_AFTER]
    if not judged:
        return
    m = actuator.model
    delay = median([d for d, _ in judged])
    fn = median([f for _, f in judged])
    spread = judged if len(judged) >= SCATTER_FITS else [
        (d, f) for _, d, f in history[-SCATTER_FITS:]]
    # The rig config's errors, as an identification's error is stated, judged as
    # reported (0.01 ms, 0.1 %): a cell of the study at a bound is within it.
    err = round((m.delay - delay) * 1e5) / 1e5
    u_d = round(_scatter([d for d, _ in spread]) * 1e5) / 1e5
    rel = round((m.natural_hz / fn - 1.0) * 1e3) / 1e3
    u_f = round(_scatter([f for _, f in spread]) / fn * 1e3) / 1e3
    act.update(judged_fits=len(judged), median_delay_ms=delay * 1e3,
               median_natural_hz=fn, config_delay_error_ms=err * 1e3,
               delay_scatter_ms=u_d * 1e3, config_natural_error=rel,
               natural_scatter=u_f)
    scat_d = f'; its {len(spread)} fits scatter by {u_d * 1e3:.2f} ms' if u_d else ''
    scat_f = f'; its {len(spread)} fits scatter by {u_f:.1%}' if u_f else ''
    _judge(reasons, notes, err, u_d, DELAY_BOUND,
           f'actuator model: the segment follows the commands with a delay of '
           f'{delay * 1e3:.2f} ms; the rig config states {m.delay * 1e3:.2f} ms, off '
           f'by {err * 1e3:+.2f} ms (beyond {DELAY_BOUND * 1e3:g} ms the '
           f'compensation moves s by more than 2 %: identify the actuator again){scat_d}',
           f'actuator model: the delay could not be checked to the '
           f'{DELAY_BOUND * 1e3:g} ms its bound needs: the segment follows with '
           f'{delay * 1e3:.2f} ms, the rig config states {m.delay * 1e3:.2f} ms (off by '
           f'{err * 1e3:+.2f} ms), and the {len(spread)} fits scatter by '
           f'{u_d * 1e3:.2f} ms; not degraded')
    _judge(reasons, notes, rel, u_f, NATURAL_BOUND,
           f'actuator model: the segment follows with a natural frequency of '
           f'{fn:.1f} Hz; the rig config states {m.natural_hz:g} Hz, off by {rel:+.1%} '
           f'(beyond {NATURAL_BOUND:.0%} the compensation moves s by more than 2 %: '
           f'identify the actuator again){scat_f}',
           f'actuator model: the natural frequency could not be checked to the '
           f'{NATURAL_BOUND:.0%} its bound needs: the segment follows with {fn:.1f} Hz, '
           f'the rig config states {m.natural_hz:g} Hz (off by {rel:+.1%}), and the '
           f'{len(spread)} fits scatter by {u_f:.1%}; not degraded')
    if sends_timed:
        notes.append(
            "actuator model: the commands' timing is from their sends (the rig "
            "echoes no applied command): a command that missed the rig's next tick "
            "reads as the actuator's delay; the fits scatter by "
            f'{u_d * 1e3:.2f} ms and {u_f:.1%}, the uncertainty of that timing')


def _judge_lateness(lat: dict | None, running: float, reasons: list) -> bool:
    """Degrade past LATE_BOUND late commands (the echo's latency); return whether."""
    if lat is None or running < JUDGE_AFTER or lat['commands'] < LATE_MIN_COMMANDS \
            or lat['late_fraction'] <= LATE_BOUND:
        return False
    reasons.append(
        f"commands late: {lat['late_fraction']:.1%} of the loop's {lat['commands']} "
        f"commands missed the rig's tick they were meant for ({lat['superseded']} "
        f"never applied; latency p50 {lat['p50_ticks']}, p99 {lat['p99_ticks']}, max "
        f"{lat['max_ticks']} ticks, in time {lat['on_time_ticks']}): beyond "
        f'{LATE_BOUND:.0%} the lateness moves s by more than 2 %. The rig echoed the '
        'commands it applied, so the actuator model is judged apart: this computer '
        'answered the rig too late (its load or stalls)'
        + _lag_hint(lat))
    return True


def _lag_hint(lat: dict) -> str:
    """Say what makes the compensation count on the lag most commands had."""
    p50 = lat['p50_ticks']
    if p50 is None or p50 <= lat['on_time_ticks']:
        return ''
    if lat.get('adapting'):
        return (f'; most act {p50} ticks after their sample, more than the {LAG_MAX} '
                'the compensation follows by itself (adapt_command_lag): this computer is '
                'too slow for the loop')
    return (f"; most act {p50} ticks after their sample: rig_bridge's command_lag {p50} "
            'makes the compensation count on it (adapt_command_lag: by itself)')


def _judge_pantograph(pan: dict | None, running: float, late: bool, reasons: list,
                      notes: list) -> None:
    """Degrade past PANTOGRAPH_BOUND of the force's s, unless the commands were late."""
    # Judged on JUDGE_AFTER of loop at least: the ramp out and the park after a short
    # loop run on the clock, not on the error (a 0.5 s loop, s 0.6 N, read 37.7 %).
    if pan is None or running < JUDGE_AFTER or pan['seconds'] < JUDGE_AFTER \
            or pan['relative_error'] is None or pan['relative_error'] <= PANTOGRAPH_BOUND:
        return
    text = (f'pantograph model: its force is off the measured one by '
            f"{pan['rms_error_n']:.2f} N rms at {FILTER_HZ:g} Hz, "
            f"{pan['relative_error']:.1%} of the force's s ({pan['force_s_n']:.1f} N; "
            f'beyond {PANTOGRAPH_BOUND:.0%} the prediction moves s by more than 2 %')
    if late:
        # Its prediction spans the horizon the compensation assumes: commands acting
        # a tick later move the force it is judged against (the exact model read
        # 36-41 % of s in realtime with 91-100 % of the commands late, 6-7 % when
        # the compensation counted on their latency). The run is degraded already.
        notes.append(text + '); not judged: the late commands (degraded above) move '
                     'this error as much as a wrong model would')
    else:
        reasons.append(text + ': identify the pantograph, panto rig frf / fit)')
