"""Identification of the pantograph on the rig: stepped-sine response and a lumped fit.

The rig's actuator moves the wire segment about a static contact point ``z0`` (the
pantograph pressed on it at its static force) through a stepped sine; per frequency
the fundamentals of the segment height ``Z`` and of the load-cell reading ``R`` are
fitted by least squares (sine, cosine and a quadratic trend, over whole cycles after a
settling part). The load cell reads the contact force less the segment's inertia
through its low-pass ``L``, so the contact force is ``F = R / L - m w^2 Z`` (the weight
and the offset are constant: they leave the fundamentals alone). Sign convention of
``panto frf``: the force on the pantograph is ``-F`` (up), so the dynamic stiffness at
the segment is ``D = -F / Z``, the apparent mass ``D / (-w^2)`` and the receptance
``1 / D``. The segment carries the contact spring in series with the panhead, so
``D = 1 / (G_hh + 1 / k_c)``, ``G_hh`` the panhead receptance of the pantograph.

The fit (:func:`fit_lumped`): a chain of 2 or 3 masses (:class:`LumpedPantograph`'s
form) whose ``D`` matches the measured one in log magnitude and phase (scipy
``least_squares`` from several deterministic starts, parameters in log space); the
static force then follows from the static force measured at ``z0``. The procedure in
full: docs/rig.md, "Know the pantograph on the rig".
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from panto_ros.physics.pantograph.lumped import chain_matrices
from panto_ros.physics.rig.config import RigConfig
from panto_ros.physics.rig.envelope import Envelope

#: Default frequencies (Hz) of the test: the frame's and the head's modes of the
#: shipped pantographs lie in 0.2-15 Hz; below 0.3 Hz a cycle costs more than 3 s.
DEFAULT_FMIN, DEFAULT_FMAX, DEFAULT_POINTS = 0.3, 20.0, 15


@dataclass(frozen=True)
class SinePlan:
    """How the stepped sine runs: frequencies, dwell and the amplitude bounds."""

    freqs: tuple[float, ...]          # Hz, ascending
    z0: float                         # m, static contact height of the segment
    max_amplitude: float = 0.02       # m, largest segment amplitude
    force_share: float = 0.25         # 1, largest force amplitude / static force
    envelope_share: float = 0.5       # 1, share of the velocity / acceleration limits used
    settle_cycles: float = 1.0        # cycles of each step not analysed ...
    settle_min: float = 0.3           # s, ... nor less than this
    measure_cycles: int = 2           # whole cycles in each window analysed ...
    measure_min: float = 0.5          # s, ... at least this long
    settle_tol: float = 0.005         # 1, two windows this close: settled ...
    max_dwell: float = 8.0            # s, ... or this long measured: taken as unsettled
    first_amplitude: float = 0.003    # m, amplitude of the first step (the force unknown)
    hold: float = 1.0                 # s, at rest at z0 before the sweep (static force)
    guard_share: float = 0.8          # 1, |F - F0| above this share of F0 aborts

    def check(self, rig: RigConfig) -> None:
        """Raise ValueError naming the value that does not fit the rig or makes no sense."""
        if not self.freqs or any(not (f > 0 and math.isfinite(f)) for f in self.freqs):
            raise ValueError(f'frequencies must be > 0, got {list(self.freqs)}')
        if list(self.freqs) != sorted(self.freqs):
            raise ValueError('frequencies must be ascending')
        lo, hi = rig.limits.stroke
        if not lo < self.z0 < hi:
            raise ValueError(f'z0 = {self.z0:g} m is outside the envelope stroke '
                             f'{[lo, hi]}')
        if self.z0 >= rig.pantograph_stop:
            raise ValueError(f'z0 = {self.z0:g} m is at or above the panhead stop '
                             f'({rig.pantograph_stop:g} m): no contact there')
        for name in ('max_amplitude', 'force_share', 'envelope_share', 'first_amplitude',
                     'guard_share'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)!r}')
        if self.force_share >= self.guard_share or self.guard_share >= 1.0:
            raise ValueError('need force_share < guard_share < 1 (contact must hold)')
        if self.measure_cycles < 1:
            raise ValueError(f'measure_cycles must be >= 1, got {self.measure_cycles}')


def default_plan(z0: float = 0.0, fmin: float = DEFAULT_FMIN, fmax: float = DEFAULT_FMAX,
                 points: int = DEFAULT_POINTS, **kw) -> SinePlan:
    """Return a plan on ``points`` log-spaced frequencies from ``fmin`` to ``fmax``."""
    if not 0 < fmin < fmax or points < 2:
        raise ValueError(f'need 0 < fmin < fmax and points >= 2, got {fmin}, {fmax}, '
                         f'{points}')
    return SinePlan(tuple(float(f) for f in np.geomspace(fmin, fmax, points)), float(z0),
                    **kw)


def load_cell_response(cutoff_hz: float, freq) -> np.ndarray:
    """First-order low-pass of the load cell's amplifier at ``freq`` (complex)."""
    return 1.0 / (1.0 + 1j * np.asarray(freq, dtype=float) / cutoff_hz)


def actuator_response(rig: RigConfig, freq: float) -> complex:
    """Segment over command of the rig's actuator model (delay, second order)."""
    a = rig.actuator
    w = 2.0 * math.pi * freq
    wn = a.omega
    return complex(wn ** 2 / (wn ** 2 - w ** 2 + 2j * a.damping * wn * w)
                   * np.exp(-1j * w * a.delay))


@dataclass
class FrfMeasurement:
    """The measured response at the segment, per frequency, and how it was taken."""

    freqs: np.ndarray            # Hz
    z: np.ndarray                # complex, segment height fundamental (m)
    force: np.ndarray            # complex, contact force fundamental (N)
    residual: np.ndarray         # N, rms of the load cell about its fitted sine and trend
    static_force: float          # N, contact force at rest at z0
    z0: float                    # m
    segment_mass: float          # kg
    cutoff_hz: float             # Hz, the load cell's low-pass corrected for
    settled: np.ndarray | None = None  # bool, whether each step settled (else max_dwell)
    dwell: np.ndarray | None = None    # s, measured at each step after its settling part
    samples: int = 0
    duration: float = 0.0        # s of rig time, sweep included
    info: dict = field(default_factory=dict)

    @property
    def stiffness(self) -> np.ndarray:
        """Dynamic stiffness at the segment, force on the pantograph up per height up."""
        return -self.force / self.z

    @property
    def apparent_mass(self) -> np.ndarray:
        """``D / (-w^2)`` (kg, complex)."""
        w = 2.0 * np.pi * self.freqs
        return self.stiffness / (-(w ** 2))

    @property
    def receptance(self) -> np.ndarray:
        """``1 / D`` (m/N, complex)."""
        return 1.0 / self.stiffness

    def _settled(self) -> np.ndarray:
        return self.settled if self.settled is not None \
            else np.ones(self.freqs.size, dtype=bool)

    def as_dict(self) -> dict:
        """Return a YAML-ready form (complex values as real and imaginary parts)."""
        def c(x):
            return {'re': [float(v) for v in np.real(x)], 'im': [float(v) for v in np.imag(x)]}
        return {'kind': 'panto rig frf', 'static_force_n': float(self.static_force),
                'z0_m': float(self.z0), 'segment_mass_kg': float(self.segment_mass),
                'load_cell_cutoff_hz': float(self.cutoff_hz), 'samples': int(self.samples),
                'duration_s': float(self.duration),
                'frequency_hz': [float(f) for f in self.freqs],
                'segment_z_m': c(self.z), 'contact_force_n': c(self.force),
                'apparent_mass_kg': c(self.apparent_mass),
                'receptance_m_per_n': c(self.receptance),
                'load_cell_residual_rms_n': [float(r) for r in self.residual],
                'settled': [bool(x) for x in self._settled()],
                'dwell_s': [float(x) for x in (self.dwell if self.dwell is not None
                                               else np.zeros(self.freqs.size))],
                'info': dict(self.info)}

    @classmethod
    def from_dict(cls, d: dict, where: str = 'measurement') -> 'FrfMeasurement':
        """Read :meth:`as_dict`'s form back; ValueError naming the missing key."""
        def need(key):
            if key not in d:
                raise ValueError(f'{where}: no {key!r} (not a `panto rig frf` file?)')
            return d[key]

        def cplx(key):
            v = need(key)
            try:
                return np.asarray(v['re'], dtype=float) + 1j * np.asarray(v['im'], dtype=float)
            except (TypeError, KeyError, ValueError):
                raise ValueError(f'{where}: {key!r} must hold lists re and im') from None
        freqs = np.asarray(need('frequency_hz'), dtype=float)
        z, force = cplx('segment_z_m'), cplx('contact_force_n')
        if freqs.ndim != 1 or freqs.size < 3 or z.shape != freqs.shape \
                or force.shape != freqs.shape:
            raise ValueError(f'{where}: frequency_hz, segment_z_m and contact_force_n must '
                             'be lists of one equal length >= 3')
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(force)) and np.all(z != 0)):
            raise ValueError(f'{where}: the response holds NaN, inf or a zero motion')
        return cls(freqs, z, force, np.asarray(d.get('load_cell_residual_rms_n',
                                                      np.zeros(freqs.size)), dtype=float),
                   float(need('static_force_n')), float(need('z0_m')),
                   float(need('segment_mass_kg')), float(need('load_cell_cutoff_hz')),
                   settled=np.asarray(d.get('settled', [True] * freqs.size), dtype=bool),
                   dwell=np.asarray(d.get('dwell_s', [0.0] * freqs.size), dtype=float),
                   samples=int(d.get('samples', 0)), duration=float(d.get('duration_s', 0.0)),
                   info=dict(d.get('info') or {}))


class FrfAborted(RuntimeError):
    """The test stopped: the envelope tripped, or the force left the band of sure contact."""


def fundamental(t: np.ndarray, x: np.ndarray, freq: float) -> tuple[complex, float]:
    """Least-squares fundamental ``X`` (``x ~ Re(X e^{iwt})``) and the rms residual.

    A quadratic trend is fitted with it, so a slow transient (the frame's mode) does not
    leak into the fundamental.
    """
    w = 2.0 * math.pi * freq
    tc = t - t.mean()
    span = max(float(np.ptp(t)), 1e-9)
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), tc / span,
                             (tc / span) ** 2])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    res = x - basis @ coef
    return complex(coef[0], -coef[1]), float(np.sqrt(np.mean(res ** 2)))


class SteppedSine:
    """The test as a sampled controller: ``command()`` then ``on_sample()``, each period.

    Starts at rest in static contact at ``plan.z0`` (the caller tared at park and
    approached). The amplitude of each step is the largest within the stroke, the
    share ``envelope_share`` of the velocity and acceleration limits, ``max_amplitude``
    and, from the stiffnesses measured so far (the worst, scaled by the frequency ratio
    squared, a mass line's growth), ``force_share`` of the static force. The command
    is divided by the actuator model's gain, so the segment moves by about that
    amplitude; between steps amplitude, frequency and gain change smoothly. The
    envelope (the bridge's :class:`.envelope.Envelope`) is checked on every sample.
    """

    def __init__(self, rig: RigConfig, plan: SinePlan, dt: float, tare: float,
                 substeps: int = 4, own_checks: bool = True):
        from panto_ros.physics.rig.compensation import ForceEstimator
        plan.check(rig)
        self.rig, self.plan, self.dt, self.tare = rig, plan, float(dt), float(tare)
        self.estimator = self.envelope = None
        if own_checks:
            # The bridge's inertia correction: the held command makes the segment's
            # acceleration jump every period, and the cell's low-pass of that saw-tooth,
            # sampled, reads as a force in phase with the velocity (0.3 N of a 0.75 N
            # response at 0.4 Hz here); the actuator model run between samples removes it.
            # Without own_checks the caller (BridgeCore) estimates the force, checks the
            # envelope and shapes the commands, and hands the force to :meth:`take`.
            self.estimator = ForceEstimator(rig, dt, substeps)
            self.estimator.tare = self.tare
            self.envelope = Envelope(rig.limits)
        self._t = self._z = self._v = None
        self.n = 0
        self._hold_n = max(1, int(round(plan.hold / dt)))
        self._steps = []
        for f in plan.freqs:
            settle = max(plan.settle_cycles / f, plan.settle_min)
            measure = max(plan.measure_cycles, math.ceil(plan.measure_min * f)) / f
            self._steps.append((f, int(round(settle / dt)), int(round(measure / dt))))
        self._k = -1        # step index (-1: the hold)
        self._i = 0         # sample index in the step
        self._phase = 0.0
        self._amp = 0.0     # segment amplitude now (m)
        self._amp_to = 0.0
        self._gain_now = abs(actuator_response(rig, plan.freqs[0]))
        self._gain_to = self._gain_now
        self._from = (plan.freqs[0], self._gain_now, 0.0)
        self._hold: list[float] = []
        self._buf: list[tuple[float, float, float]] = []
        self._prev_window = None
        self._probed = False
        self._backoffs = 0
        self.static_force = math.nan
        self.done = False
        # per step: frequency, Z, F, load-cell residual, dwell, settled
        self._out: list[tuple[float, complex, complex, float, float, bool]] = []

    def _amplitude(self, f: float) -> float:
        p, lim = self.plan, self.rig.limits
        w = 2.0 * math.pi * f
        lo, hi = lim.stroke
        room = min(p.z0 - lo, hi - p.z0, self.rig.pantograph_stop - p.z0)
        a = min(p.max_amplitude, 0.5 * room, p.envelope_share * lim.velocity / w,
                p.envelope_share * lim.acceleration / w ** 2)
        if self._out:
            # Near a natural frequency the force nearly vanishes: the worst of all the
            # steps so far, grown as a mass line's, bounds the stiffness ahead.
            stiff = max(abs(force / z) * max(1.0, (f / fj) ** 2)
                        for fj, z, force, *_ in self._out)
            a = min(a, p.force_share * abs(self.static_force) / stiff)
        else:
            a = min(a, p.first_amplitude)
        return a

    def command(self) -> float:
        """Return the command (m) for the coming period."""
        p = self.plan
        if self.done or self._k < 0:
            return self._sent(p.z0)
        f, settle, _ = self._steps[self._k]
        # Over the settling part amplitude, frequency and actuator gain pass smoothly
        # (raised cosine) from the step before: a jump in the segment's position or
        # velocity rings the panhead on the contact spring (13 Hz, 1 % damping on the
        # EN 50318 model), which then leaks into every step after.
        s = min(1.0, self._i / settle) if settle else 1.0
        shape = 0.5 - 0.5 * math.cos(math.pi * s)
        f0, g0, a0 = self._from
        amp = a0 + (self._amp_to - a0) * shape
        gain = g0 + (self._gain_to - g0) * shape
        self._amp = amp
        self._gain_now = gain
        self._phase += 2.0 * math.pi * (f0 + (f - f0) * shape) * self.dt
        return self._sent(p.z0 + amp / gain * math.sin(self._phase))

    def _sent(self, u: float) -> float:
        if self._t is not None and self.estimator is not None:
            self.estimator.commanded(self._t, u)
        return u

    def _start_step(self, k: int) -> None:
        self._k, self._i = k, 0
        f = self._steps[k][0]
        self._from = (self._steps[k - 1][0] if k else f, self._gain_now, self._amp)
        self._amp_to = self._amplitude(f)
        self._gain_to = abs(actuator_response(self.rig, f))
        self._buf = []
        self._prev_window = None
        self._backoffs = 0

    def on_sample(self, t: float, load_cell: float, z: float, v: float,
                  a: float | None = None) -> None:
        """Take a sample: the first at rest at z0, then one per period commanded.

        ``a``: the accelerometer's reading, where the rig has one.
        """
        if self.done:
            return
        force = self.estimator.force(load_cell, t, z, v, a)
        # The bridge's envelope on every sample (acceleration from the velocities where
        # there is no accelerometer, as the bridge's), contact loss included.
        a_env, dz_dt = (0.0 if a is None else a), None
        if self._t is not None and t > self._t:
            dz_dt = (z - self._z) / (t - self._t)
            if a is None:
                a_env = (v - self._v) / (t - self._t)
        self._t, self._z, self._v = float(t), float(z), float(v)
        trip = self.envelope.check(t, z=z, v=v, a=a_env, force=force,
                                   extra={'load-cell reading': load_cell}, dz_dt=dz_dt)
        if trip is not None:
            raise FrfAborted(f'envelope: {trip.reason} (at t = {t:.3f} s)')
        self.take(t, z, force)

    def take(self, t: float, z: float, force: float) -> None:
        """Take one sample's segment height and contact-force estimate (checked already).

        Raises FrfAborted when the force leaves the band of sure contact.
        """
        if self.done:
            return
        self.n += 1
        if self._k < 0:
            self._hold.append(force)
            if len(self._hold) >= self._hold_n:
                tail = self._hold[len(self._hold) // 2:]
                self.static_force = float(np.mean(tail))
                if not self.static_force > 0:
                    raise FrfAborted(f'no contact at z0 = {self.plan.z0:g} m: static force '
                                     f'{self.static_force:.2f} N')
                self._start_step(0)
            return
        dev = abs(force - self.static_force)
        soft = 0.5 * (self.plan.force_share + self.plan.guard_share) * self.static_force
        if dev > soft and dev <= self.plan.guard_share * self.static_force \
                and self._backoffs < 6:
            # A resonance sharper than the amplitude's forecast: halve the amplitude
            # (smoothly, as between steps) and measure the step again.
            self._backoffs += 1
            f = self._steps[self._k][0]
            self._from = (f, self._gain_now, self._amp)
            self._amp_to = 0.5 * self._amp
            self._i, self._buf, self._prev_window = 0, [], None
            return
        if dev > self.plan.guard_share * self.static_force:
            raise FrfAborted(f'force {force:.1f} N at t = {t:.3f} s, '
                             f'{self.plan.guard_share:.0%} of the static '
                             f'{self.static_force:.1f} N away from it, at '
                             f'{self._steps[self._k][0]:.3g} Hz: the contact may not hold')
        f, settle, window = self._steps[self._k]
        if self._i >= settle:
            self._buf.append((t, z, force))
        self._i += 1
        if self._i >= settle and len(self._buf) >= window:
            self._window(f)

    def _window(self, f: float) -> None:
        """One window of whole cycles measured: accept the step once two agree.

        A transient (a mode swept through on the way here: the frame on the head
        spring at 2.7 Hz, the panhead on the contact spring at 13 Hz) decays in a time
        of its own; consecutive windows agreeing within ``settle_tol`` plus three
        standard deviations of the load cell's noise say it has.
        """
        p = self.plan
        b = np.asarray(self._buf)
        self._buf = []
        t, z, r = b[:, 0], b[:, 1], b[:, 2]
        zf, _ = fundamental(t, z, f)
        rf, res = fundamental(t, r, f)
        # the estimate carries the cell's low-pass (its inertia term is aligned with it)
        force = rf / complex(load_cell_response(self.rig.load_cell.cutoff_hz, f))
        dwell = (self._i - self._steps[self._k][1]) * self.dt
        prev, self._prev_window = self._prev_window, (zf, force)
        settled = False
        if prev is not None:
            d_now, d_prev = force / zf, prev[1] / prev[0]
            noise = 3.0 * 2.0 * self.rig.load_cell.noise_rms / math.sqrt(t.size) / abs(force)
            settled = abs(d_now - d_prev) <= (p.settle_tol + noise) * abs(d_now)
        probe = self._k == 0 and not self._probed
        if not (settled or probe) and dwell < p.max_dwell:
            return
        self._out.append((f, zf, force, res, dwell, settled))
        if probe:
            # The first step probed at a small amplitude (the force was unknown): once
            # more at the amplitude it allows, where the frame's spring shows best.
            self._probed = True
            if self._amplitude(f) > 2.0 * self._amp:
                self._start_step(0)  # its amplitude from the probe, still in _out
            self._out.pop()
            return  # else measured on, at the probe's amplitude, until it settles
        if self._k + 1 < len(self._steps):
            self._start_step(self._k + 1)
        else:
            self.done = True

    def measurement(self, info: dict | None = None) -> FrfMeasurement:
        """Return the measurement (after ``done``)."""
        if not self.done:
            raise RuntimeError('the stepped sine has not finished')
        o = self._out
        return FrfMeasurement(
            freqs=np.array([x[0] for x in o]), z=np.array([x[1] for x in o]),
            force=np.array([x[2] for x in o]), residual=np.array([x[3] for x in o]),
            static_force=self.static_force, z0=self.plan.z0,
            segment_mass=self.rig.segment_mass, cutoff_hz=self.rig.load_cell.cutoff_hz,
            settled=np.array([x[5] for x in o], dtype=bool),
            dwell=np.array([x[4] for x in o]),
            samples=self.n, duration=self.n * self.dt, info=dict(info or {}))


def run_virtual(pantograph, rig: RigConfig, plan: SinePlan, *, dt: float = 1e-3,
                substeps: int = 4, seed: int = 0, contact=None,
                true_rig: RigConfig | None = None) -> FrfMeasurement:
    """Run the stepped sine on a batch :class:`.plant.VirtualRig` with ``pantograph``.

    As the batch loop does (:func:`.loop.run_loop`): tare parked, then static contact at
    ``z0``; the load cell's offset, noise and low-pass are those of the rig config.
    ``true_rig``: the rig simulated when it is not the one the test is told (``rig``), as
    in :func:`.loop.run_loop`: an actuator identified with some error.
    """
    from panto_ros.physics.rig.plant import VirtualRig
    virtual = VirtualRig(pantograph, true_rig or rig, dt, substeps=substeps, seed=seed,
                         contact=contact)
    s = virtual.reset(rig.park)
    readings = [s.load_cell]
    while len(readings) < rig.tare_samples:
        s = virtual.step(rig.park)
        readings.append(s.load_cell)
    tare = float(np.mean(readings))
    s = virtual.reset(plan.z0)
    test = SteppedSine(rig, plan, dt, tare, substeps)
    test.on_sample(s.t, s.load_cell, s.z, s.v)
    while not test.done:
        s = virtual.step(test.command())
        test.on_sample(s.t, s.load_cell, s.z, s.v, s.a if rig.accelerometer else None)
    return test.measurement({'tare_n': tare,
                             'saturated_substeps': virtual.actuator.saturated})


# --- the fit -------------------------------------------------------------------------

def segment_stiffness(masses, stiffness, damping, freqs, contact_stiffness: float,
                      contact_damping: float = 0.0) -> np.ndarray:
    """``D = 1 / (G_hh + 1 / k_c)`` of a chain at ``freqs`` (complex).

    A chain's driving point at its top is a continued fraction: looking down from body
    i, element i in series with body i-1 and all below it (the fit calls this some
    ten thousand times: a matrix solve per frequency would cost ten times as much).
    """
    w = 2.0 * np.pi * np.asarray(freqs, dtype=float)
    w2 = w ** 2
    below = stiffness[0] + 1j * w * damping[0]
    for i in range(1, len(masses)):
        element = stiffness[i] + 1j * w * damping[i]
        below = 1.0 / (1.0 / element + 1.0 / (below - w2 * masses[i - 1]))
    head = below - w2 * masses[-1]
    kc = contact_stiffness + 1j * w * contact_damping
    return 1.0 / (1.0 / head + 1.0 / kc)


def natural_frequencies(masses, stiffness) -> np.ndarray:
    """Undamped natural frequencies (Hz) of the chain, ascending."""
    from scipy.linalg import eigh
    M, _, K = chain_matrices(masses, stiffness, np.zeros(len(masses)))
    w2 = np.clip(eigh(K, M, eigvals_only=True), 0.0, None)
    return np.sqrt(w2) / (2.0 * np.pi)


@dataclass
class LumpedFit:
    """A fitted chain, its natural frequencies and how well it explains the measurement."""

    masses: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    static_force: float
    natural_hz: np.ndarray
    rms_log_mag: float       # rms of ln|D_fit / D_meas| (about the relative error)
    rms_phase_deg: float     # rms of the phase error (deg)
    max_rel_error: float     # largest |D_fit - D_meas| / |D_meas|
    contact_stiffness: float
    starts: int              # least-squares starts run
    used: int = 0            # frequencies fitted (the settled ones)
    degenerate: list = field(default_factory=list)  # parameters on a bound that matters

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {'masses_kg': self.masses.tolist(), 'stiffness_n_per_m': self.stiffness.tolist(),
                'damping_ns_per_m': self.damping.tolist(),
                'static_force_n': self.static_force,
                'natural_frequencies_hz': self.natural_hz.tolist(),
                'residual': {'rms_log_magnitude': self.rms_log_mag,
                             'rms_phase_deg': self.rms_phase_deg,
                             'max_relative_error': self.max_rel_error},
                'contact_stiffness_n_per_m': self.contact_stiffness, 'starts': self.starts,
                'frequencies_used': self.used, 'degenerate': list(self.degenerate)}

    def pantograph(self, name: str = 'fitted'):
        """Return the fitted chain as a :class:`LumpedPantograph` (what its config builds)."""
        from panto_ros.physics.pantograph.lumped import LumpedPantograph
        return LumpedPantograph(self.masses, self.stiffness, self.damping, self.static_force,
                                name=name)

    def config(self, source: str, description: str = '') -> dict:
        """Return a pantograph config mapping (config/pantographs schema, ``model: lumped``)."""
        n = self.masses.size
        names = ['frame', 'head'] if n == 2 else \
            [f'mass_{i}' for i in range(n - 1)] + ['head']
        return {'model': 'lumped',
                'description': description or f'{n}-mass lumped model fitted on the rig',
                'source': source,
                'parameters': {'masses': [round(float(v), 6) for v in self.masses],
                               'stiffness': [round(float(v), 6) for v in self.stiffness],
                               'damping': [round(float(v), 6) for v in self.damping],
                               'static_force': round(float(self.static_force), 6),
                               'body_names': names}}


def _static_force(masses, stiffness, damping, z0: float, force0: float,
                  contact_stiffness: float) -> float:
    """Return the static uplift (on the frame) pressing with ``force0`` at height z0.

    ``(K + k_c e_h e_h^T) y = S e_a + k_c z0 e_h`` and ``F = k_c (y_h - z0)``: linear in S.
    """
    _, _, K = chain_matrices(masses, stiffness, damping)
    n = len(masses)
    e_a, e_h = np.zeros(n), np.zeros(n)
    e_a[0], e_h[-1] = 1.0, 1.0
    kk = K + contact_stiffness * np.outer(e_h, e_h)

    def contact(uplift):
        y = np.linalg.solve(kk, uplift * e_a + contact_stiffness * z0 * e_h)
        return contact_stiffness * (y[-1] - z0)
    f_zero = contact(0.0)
    return float((force0 - f_zero) / (contact(1.0) - f_zero))


def fit_lumped(meas: FrfMeasurement, n_masses: int = 2, *,
               contact_stiffness: float | None = None, contact_damping: float = 0.0,
               starts: int = 12, seed: int = 0) -> LumpedFit:
    """Fit a chain of ``n_masses`` to the measured dynamic stiffness (see the module doc)."""
    from scipy.optimize import least_squares

    from panto_ros.physics.contact import DEFAULT_STIFFNESS
    if n_masses not in (2, 3):
        raise ValueError(f'n_masses must be 2 or 3, got {n_masses!r}')
    kc = float(contact_stiffness or DEFAULT_STIFFNESS)
    # Steps that never settled (a lightly damped mode ringing on) are left out.
    use = meas._settled()
    if use.sum() < 3 * n_masses:
        use = np.ones(meas.freqs.size, dtype=bool)
    d = meas.stiffness[use]
    if d.size < 3 * n_masses:
        raise ValueError(f'{d.size} frequencies are too few to fit {3 * n_masses} parameters '
                         f'(need >= {3 * n_masses})')
    log_d = np.log(d)
    freqs = meas.freqs[use]
    n = n_masses
    # bounds (log space): masses 0.1-500 kg, springs 1e-3-1e6 N/m, dampers 1e-3-1e4 Ns/m
    lo = np.log(np.r_[[0.1] * n, [1e-3] * n, [1e-3] * n])
    hi = np.log(np.r_[[500.0] * n, [1e6] * n, [1e4] * n])

    def split(p):
        e = np.exp(p)
        return e[:n], e[n:2 * n], e[2 * n:]

    def residual(p):
        m, k, c = split(p)
        with np.errstate(all='ignore'):
            r = np.log(segment_stiffness(m, k, c, freqs, kc, contact_damping)) - log_d
        # the phase wraps at +-pi: the nearer branch
        im = (r.imag + np.pi) % (2.0 * np.pi) - np.pi
        out = np.concatenate([r.real, im])
        return np.where(np.isfinite(out), out, 1e3)

    rng = np.random.default_rng(seed)
    # Screen: the cost of many random chains at once (the continued fraction
    # broadcasts), the least-squares fit started from the best few. From random starts
    # alone, one in 24 found a 3-mass chain's minimum.
    total = float(np.clip(np.median(np.abs(meas.apparent_mass[use])), 1.0, 200.0))
    n_screen = 20000
    m0 = np.clip(total * rng.dirichlet(np.ones(n), n_screen), 0.2, 400.0)
    k0 = np.exp(rng.uniform(np.log(1.0), np.log(1e5), (n_screen, n)))
    c0 = np.exp(rng.uniform(np.log(1e-2), np.log(1e3), (n_screen, n)))
    with np.errstate(all='ignore'):
        d0 = segment_stiffness(m0.T[..., None], k0.T[..., None], c0.T[..., None], freqs, kc,
                               contact_damping)
        r0 = np.log(d0) - log_d
        cost0 = np.sum(r0.real ** 2 + ((r0.imag + np.pi) % (2.0 * np.pi) - np.pi) ** 2, axis=1)
    cost0 = np.where(np.isfinite(cost0), cost0, np.inf)
    best = None
    tried = 0
    for j in np.argsort(cost0)[:starts]:
        p0 = np.clip(np.log(np.r_[m0[j], k0[j], c0[j]]), lo + 1e-9, hi - 1e-9)
        r = least_squares(residual, p0, bounds=(lo, hi), x_scale=1.0, max_nfev=400)
        if best is None or r.cost < best.cost:
            best = r
        tried += 1
    m, k, c = split(best.x)
    # A mass on either bound, a spring on its upper one or a mode far above the band is
    # a body the response does not show (a chain with more bodies than the pantograph
    # has): no model to use. A damper on its lower bound is an undamped element, a
    # spring there a free one.
    near = 1e-3
    degenerate = [f'masses[{i}] = {m[i]:.4g} kg' for i in range(n)
                  if best.x[i] < lo[i] + near or best.x[i] > hi[i] - near]
    degenerate += [f'stiffness[{i}] = {k[i]:.4g} N/m' for i in range(n)
                   if best.x[n + i] > hi[n + i] - near]
    natural = natural_frequencies(m, k)
    degenerate += [f'a mode at {f:.4g} Hz, above twice the highest frequency measured'
                   for f in natural if f > 2.0 * freqs.max()]
    res = residual(best.x)
    with np.errstate(all='ignore'):
        d_fit = segment_stiffness(m, k, c, freqs, kc, contact_damping)
    static = _static_force(m, k, c, meas.z0, meas.static_force, kc)
    return LumpedFit(masses=m, stiffness=k, damping=c, static_force=float(static),
                     natural_hz=natural,
                     rms_log_mag=float(np.sqrt(np.mean(res[:freqs.size] ** 2))),
                     rms_phase_deg=float(np.degrees(np.sqrt(np.mean(res[freqs.size:] ** 2)))),
                     max_rel_error=float(np.max(np.abs(d_fit - d) / np.abs(d))),
                     contact_stiffness=kc, starts=tried, used=int(use.sum()),
                     degenerate=degenerate)
