"""Panhead frequency response: exact for a linear model, as a rig measures it otherwise.

The pantograph is put against a displacement-driven exciter ``z_e = A sin(2 pi f t)``
through a linear spring ``k_e`` (default 50 kN/m, the EN 50318 contact stiffness); per
frequency the transmissibility ``T = Z_h / Z_e``, the receptance ``H = Z_h / F`` and the
apparent mass. ``exact``: the harmonic solution of the model's linear(ised) form, and its
modes. ``stepped sine`` (the rig emulation, for non-linear models): time integration
frequency by frequency until settled, resonances by a rational-fraction fit
(:func:`fit_poles`). Only the :class:`panto_ros.physics.pantograph.base.Pantograph`
interface is used. The methods in full: docs/models.md, "Frequency response".
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from panto_ros.physics.integrate import rk4_step

DEFAULT_EXCITER_STIFFNESS = 50_000.0  # N/m


@dataclass
class FrfPoint:
    """The settled response at one frequency."""

    freq: float
    head: complex          # fundamental of z_h (m)
    force: complex         # fundamental of F on the head (N)
    dwell: float           # simulated time spent at this frequency (s)
    settled: bool
    state: np.ndarray = field(repr=False, default=None)


@dataclass
class FrfResult:
    """A swept frequency response."""

    freqs: np.ndarray
    transmissibility: np.ndarray
    receptance: np.ndarray
    apparent_mass: np.ndarray
    peaks_hz: list
    peak_damping: list
    peak_max_hz: list
    poles: list
    receptance_peaks_hz: list
    amplitude: float
    exciter_stiffness: float
    unsettled_hz: list
    method: str
    #: per frequency: whether the point is a settled (or exact) response
    settled: np.ndarray = None

    def as_dict(self) -> dict:
        """Return the JSON form."""
        return {
            'method': self.method,
            'amplitude_m': self.amplitude,
            'exciter_stiffness_n_per_m': self.exciter_stiffness,
            'peaks_hz': [round(f, 4) for f in self.peaks_hz],
            'peak_damping_ratio': [None if not math.isfinite(z) else round(z, 4)
                                   for z in self.peak_damping],
            'peak_max_hz': [round(f, 4) for f in self.peak_max_hz],
            'poles': [{'frequency_hz': round(f, 4), 'damping_ratio': round(z, 4)}
                      for f, z in self.poles],
            'receptance_peaks_hz': [round(f, 4) for f in self.receptance_peaks_hz],
            'unsettled_hz': self.unsettled_hz,
            'settled': (None if self.settled is None
                        else [bool(v) for v in self.settled]),
            'freq_hz': self.freqs.tolist(),
            'transmissibility_abs': np.abs(self.transmissibility).tolist(),
            'transmissibility_phase_deg': np.degrees(np.angle(self.transmissibility)).tolist(),
            'receptance_abs_m_per_n': np.abs(self.receptance).tolist(),
            'receptance_phase_deg': np.degrees(np.angle(self.receptance)).tolist(),
            'apparent_mass_abs_kg': np.abs(self.apparent_mass).tolist(),
            'apparent_mass_phase_deg': np.degrees(np.angle(self.apparent_mass)).tolist(),
        }


class SineRig:
    """A displacement-driven exciter on a pantograph's contact point."""

    def __init__(self, model, amplitude: float = 0.01,
                 exciter_stiffness: float = DEFAULT_EXCITER_STIFFNESS, dt_max: float = 1e-3,
                 steps_per_cycle: int = 64, window_time: float = 0.5,
                 settle_tol: float = 1e-3, max_dwell: float = 30.0):
        if not amplitude > 0:
            raise ValueError(f'amplitude must be > 0, got {amplitude!r}')
        if not exciter_stiffness > 0:
            raise ValueError(f'exciter stiffness must be > 0, got {exciter_stiffness!r}')
        self.model = model
        self.amplitude = float(amplitude)
        self.k = float(exciter_stiffness)
        self.dt_max = float(dt_max)
        self.steps_per_cycle = int(steps_per_cycle)
        self.window_time = float(window_time)
        self.settle_tol = float(settle_tol)
        self.max_dwell = float(max_dwell)
        self.rest = np.asarray(model.static_state(0.0, self.k), dtype=float)

    def _window(self, x, freq, n_cycles, n_per):
        """Integrate ``n_cycles`` whole cycles; return the end state and the fundamentals."""
        model, k, amp = self.model, self.k, self.amplitude
        w = 2.0 * math.pi * freq
        dt = 1.0 / (freq * n_per)

        def f(t, xx):
            z_e = amp * math.sin(w * t)
            return model.rhs(t, xx, k * (model.head(xx)[0] - z_e), 0.0)
        n = n_cycles * n_per
        zh = np.empty(n)
        force = np.empty(n)
        t = 0.0
        for i in range(n):
            x = rk4_step(f, t, x, dt)
            x = model.project(x)
            t = (i + 1) * dt
            z = model.head(x)[0]
            zh[i] = z
            force[i] = -k * (z - amp * math.sin(w * t))
        phase = np.exp(-1j * w * dt * np.arange(1, n + 1))
        return x, 2.0 * np.mean(zh * phase), 2.0 * np.mean(force * phase)

    def measure(self, freq: float, start: np.ndarray | None = None) -> FrfPoint:
        """Dwell at ``freq`` until the response settles; return its fundamentals."""
        x = self.rest.copy() if start is None else np.array(start, dtype=float)
        n_per = max(self.steps_per_cycle, int(math.ceil(1.0 / (freq * self.dt_max))))
        # whole cycles per window: at least 2, or 1 below 1 Hz (a cycle outlasts the
        # transients of the frequency step there)
        n_cycles = max(1 if freq < 1.0 else 2, int(math.ceil(self.window_time * freq)))
        window = n_cycles / freq
        prev = None
        dwell = 0.0
        while True:
            x, zh, fo = self._window(x, freq, n_cycles, n_per)
            dwell += window
            if not np.all(np.isfinite(x)):
                raise RuntimeError(f'the model diverged at {freq:g} Hz')
            if prev is not None:
                dz = abs(zh - prev[0]) / max(abs(zh), 1e-12)
                df = abs(fo - prev[1]) / max(abs(fo), 1e-9)
                if dz < self.settle_tol and df < self.settle_tol:
                    return FrfPoint(freq, zh, fo, dwell, True, x)
            if dwell >= self.max_dwell:
                return FrfPoint(freq, zh, fo, dwell, False, x)
            prev = (zh, fo)


def _measure_across(rig: SineRig, lo: FrfPoint, hi: FrfPoint, n: int = 9) -> list:
    """Measure ``n - 2`` more log-spaced points between two grid points across a peak."""
    pts = [lo]
    for f in np.geomspace(lo.freq, hi.freq, n)[1:-1]:
        pts.append(rig.measure(float(f), pts[-1].state))
    return pts[1:]


def fit_poles(freqs, trans, n_modes: int, iterations: int = 8) -> list[tuple[float, float]]:
    """Fit ``T(s) = N(s) / D(s)`` (both of degree ``2 n_modes``) to measured points.

    Levy's linear least squares, re-weighted by ``1 / |D|`` of the previous pass
    (Sanathanan-Koerner), with ``s`` scaled by the band's geometric centre: the
    rational-fraction curve fit of modal-test software. Exact for a linear model with
    at most ``n_modes`` modes. Returns ``(|lambda| / 2 pi, damping ratio)`` of each
    complex pole pair, ascending.
    """
    f = np.asarray(freqs, dtype=float)
    t = np.asarray(trans, dtype=complex)
    wc = 2.0 * math.pi * math.sqrt(f.min() * f.max())
    x = 1j * 2.0 * math.pi * f / wc
    d = 2 * n_modes
    weight = np.ones(len(f))
    den = np.ones(1)
    for _ in range(iterations):
        cols = [t * x ** k for k in range(1, d + 1)] + [-(x ** k) for k in range(d + 1)]
        a = np.column_stack(cols) * weight[:, None]
        rhs = -t * weight
        sol, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]),
                                  np.concatenate([rhs.real, rhs.imag]), rcond=None)
        den = np.concatenate([[1.0], sol[:d]])
        weight = 1.0 / np.maximum(np.abs(np.polyval(den[::-1], x)), 1e-300)
    roots = np.roots(den[::-1]) * wc
    out = [(float(abs(r) / (2.0 * math.pi)), float(-r.real / abs(r)))
           for r in roots if r.imag > 0]
    return sorted(out)


def _grid_peaks(freqs: np.ndarray, mag: np.ndarray) -> list[float]:
    """Local maxima of ``mag`` on the grid, placed by a parabola in log magnitude."""
    out = []
    for i in range(1, len(mag) - 1):
        if mag[i] > mag[i - 1] and mag[i] >= mag[i + 1]:
            y0, y1, y2 = np.log(mag[i - 1:i + 2])
            den = y0 - 2.0 * y1 + y2
            shift = 0.5 * (y0 - y2) / den if den < 0 else 0.0
            step = 0.5 * (freqs[i + 1] - freqs[i - 1])
            out.append(float(freqs[i] + shift * step))
    return out


def default_grid(fmin: float = 0.1, fmax: float = 20.0, points: int = 80) -> np.ndarray:
    """Log-spaced frequencies from ``fmin`` to ``fmax`` (Hz)."""
    return np.geomspace(fmin, fmax, points)


METHODS = ('auto', 'exact', 'stepped-sine')


def frequency_response(model, freqs=None, *, method: str = 'auto', amplitude: float = 0.01,
                       exciter_stiffness: float = DEFAULT_EXCITER_STIFFNESS,
                       refine: bool = True, **rig_options) -> FrfResult:
    """Frequency response of ``model``'s panhead on the exciter (docs/models.md).

    Parameters
    ----------
    model : Pantograph
        Any pantograph model.
    freqs : array_like of float, optional
        Frequencies (Hz), positive and ascending; default :func:`default_grid`, 80
        log-spaced points over 0.1-20 Hz.
    method : {'auto', 'exact', 'stepped-sine'}
        ``exact``: the harmonic solution of the model's ``linear_mck()`` or, for a
        non-linear model, of its ``linearise()`` (the small-amplitude limit).
        ``stepped-sine``: time integration as a rig measures it. ``auto``: ``exact``
        when the model is linear (``linear_mck()`` is not None), else ``stepped-sine``.
    amplitude : float
        Exciter displacement amplitude (m); the exact response does not depend on it.
    exciter_stiffness : float
        Spring ``k_e`` between the exciter and the contact point (N/m).
    refine : bool
        Stepped sine only: identify each peak of ``|T|`` by measuring across it and
        fitting a rational fraction; ``False`` places it by a parabola on the grid.
    **rig_options
        Stepped sine only: options of :class:`SineRig` (``dt_max``,
        ``steps_per_cycle``, ``window_time``, ``settle_tol``, ``max_dwell``).

    Returns
    -------
    FrfResult
        The transmissibility, receptance and apparent mass at ``freqs``, the resonances
        on the exciter (``peaks_hz``, ``peak_damping``), the receptance peaks and, for
        the stepped sine, the frequencies that did not settle (``unsettled_hz``).

    Raises
    ------
    ValueError
        Bad frequencies, an unknown method, or ``exact`` for a model without a
        linearisation in ``[q, q']`` state coordinates.
    """
    freqs = default_grid() if freqs is None else np.asarray(freqs, dtype=float)
    if freqs.ndim != 1 or not len(freqs) or np.any(freqs <= 0) or np.any(np.diff(freqs) <= 0):
        raise ValueError('frequencies must be positive and ascending')
    if method not in METHODS:
        raise ValueError(f'unknown FRF method {method!r}; choose from {", ".join(METHODS)}')
    if not exciter_stiffness > 0:
        raise ValueError(f'exciter stiffness must be > 0, got {exciter_stiffness!r}')
    if method == 'auto':
        method = 'exact' if model.linear_mck() is not None else 'stepped-sine'
    if method == 'exact':
        return exact_response(model, freqs, amplitude=amplitude,
                              exciter_stiffness=exciter_stiffness)
    return _stepped_sine(model, freqs, amplitude, exciter_stiffness, refine, rig_options)


def linear_system(model, exciter_stiffness: float = DEFAULT_EXCITER_STIFFNESS):
    """Return ``(M, C, K, e_h, source)`` of the model's linear(ised) form.

    ``source`` is ``'linear_mck'`` for a linear model, ``'linearise'`` otherwise. ``e_h``
    (the head's row) is read off ``head``'s velocity about the static state on the
    exciter spring, which for a state ``[q, q']`` is the Jacobian of the head height.
    Raises ValueError when there is no linearisation or the state is not ``[q, q']``.
    """
    label = model.name or type(model).__name__
    mck, source = model.linear_mck(), 'linear_mck'
    if mck is None:
        mck, source = model.linearise(), 'linearise'
    if mck is None:
        raise ValueError(f'{label} has no linearisation; use the stepped sine')
    m, c, k = (np.asarray(a, dtype=float) for a in mck)
    n = m.shape[0]
    if model.n_state != 2 * n:
        raise ValueError(f'{label}: state of length {model.n_state} is not [q, dq] of the '
                         f'{n} linearised coordinates; use the stepped sine')
    try:
        x0 = np.array(model.static_state(0.0, exciter_stiffness), dtype=float)
        x0[n:] = 0.0
    except ValueError:
        x0 = np.zeros(model.n_state)
    e = np.eye(model.n_state)
    v0 = model.head(x0)[1]
    head = np.array([model.head(x0 + e[n + i])[1] - v0 for i in range(n)])
    return m, c, k, head, source


def _modes(m, c, k, head=None):
    """Return ``(f_n, zeta)`` of the underdamped modes of ``M q'' + C q' + K q = 0``.

    ``|lambda| / 2 pi`` and ``-Re lambda / |lambda|`` of each eigenvalue pair of the
    first-order system, ascending; with ``head``, only the modes the head takes part in.
    Modes of damping ratio ``1 / sqrt 2`` and above make no resonance peak and are left
    out.
    """
    n = m.shape[0]
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -np.linalg.solve(m, k)
    a[n:, n:] = -np.linalg.solve(m, c)
    lam, vec = np.linalg.eig(a)
    undamped = not np.any(c)
    out = []
    for j in np.nonzero(lam.imag > 0)[0]:
        r = lam[j]
        zeta = float(-r.real / abs(r))
        if undamped or abs(zeta) < 1e-12:
            zeta = 0.0  # round-off of an undamped mode's eigenvalue
        if zeta >= math.sqrt(0.5):
            continue
        if head is not None:
            shape = vec[:n, j]
            if abs(head @ shape) <= 1e-9 * np.linalg.norm(shape) * np.linalg.norm(head):
                continue
        out.append((float(abs(r) / (2.0 * math.pi)), zeta))
    return sorted(out)


def exact_response(model, freqs, *, amplitude: float = 0.01,
                   exciter_stiffness: float = DEFAULT_EXCITER_STIFFNESS) -> FrfResult:
    """Exact harmonic response of the model's linear(ised) form on the exciter spring.

    Solves ``(K + k_e e_h e_h^T - w^2 M + i w C) q = k_e e_h`` per frequency (unit
    exciter displacement); ``T = e_h . q``, ``F = -k_e (T - 1)``, ``H = T / F``. The
    resonances on the exciter are the modes of ``(M, C, K + k_e e_h e_h^T)`` in the band
    of ``freqs``, the receptance peaks those of ``(M, C, K)`` (the natural frequencies);
    ``peak_max_hz`` are the maxima of ``|T|`` on a fine grid (200 points a decade).
    """
    freqs = np.asarray(freqs, dtype=float)
    k_e = float(exciter_stiffness)
    m, c, k, head, source = linear_system(model, k_e)
    kk = k + k_e * np.outer(head, head)

    def trans(f):
        w = 2.0 * np.pi * np.asarray(f, dtype=float)
        dyn = kk[None] - (w ** 2)[:, None, None] * m[None] + 1j * w[:, None, None] * c[None]
        rhs = np.broadcast_to(k_e * head.astype(complex), (len(w), len(head)))
        with np.errstate(all='ignore'):
            q = np.linalg.solve(dyn, rhs[..., None])[..., 0]
        return q @ head
    t = trans(freqs)
    force = -k_e * (t - 1.0)
    w = 2.0 * np.pi * freqs
    with np.errstate(divide='ignore', invalid='ignore'):
        recept = t / force
        app = force / (-(w ** 2) * t)
    lo, hi = freqs[0], freqs[-1]
    coupled = [(f, z) for f, z in _modes(m, c, kk, head) if lo <= f <= hi]
    free = [(f, z) for f, z in _modes(m, c, k, head) if lo <= f <= hi]
    fine = np.geomspace(lo, hi, max(3, int(200 * math.log10(hi / lo)) + 1))
    with np.errstate(all='ignore'):
        fine_mag = np.abs(trans(fine))
    fine_mag = np.clip(np.nan_to_num(fine_mag, posinf=np.finfo(float).max), 1e-300, None)
    # an undamped mode's |T| is infinite at the mode itself, which the grid only nears
    undamped = [f for f, z in coupled if z == 0.0]
    step = fine[1] / fine[0]
    maxima = sorted(undamped + [f for f in _grid_peaks(fine, fine_mag)
                                if all(abs(math.log(f / u)) > math.log(step) for u in undamped)])
    where = 'linear_mck()' if source == 'linear_mck' else 'linearise() (small-amplitude limit)'
    return FrfResult(freqs, t, recept, app, [f for f, _ in coupled], [z for _, z in coupled],
                     maxima, coupled, [f for f, _ in free], amplitude, k_e, [],
                     f'exact linear response of {where} on an exciter spring of '
                     f'{k_e:g} N/m; resonances are the modes of (M, C, K + k_e e_h e_h^T), '
                     f'receptance peaks those of (M, C, K)',
                     np.ones(len(freqs), dtype=bool))


def _stepped_sine(model, freqs, amplitude, exciter_stiffness, refine, rig_options):
    """Stepped-sine measurement (docs/models.md, "Frequency response")."""
    rig = SineRig(model, amplitude, exciter_stiffness, **rig_options)
    points = []
    state = None
    for f in freqs:
        p = rig.measure(float(f), state)
        points.append(p)
        state = p.state
    head = np.array([p.head for p in points])
    force = np.array([p.force for p in points])
    settled = np.array([p.settled for p in points], dtype=bool)
    w = 2.0 * np.pi * freqs
    trans = head / (-1j * amplitude)  # z_e = A sin(w t) has the phasor -i A
    recept = head / force
    app = force / (-(w ** 2) * head)
    mag = np.abs(trans)
    # peaks only from settled points: an unsettled one carries transients, not the FRF
    ok = np.nonzero(settled)[0]
    maxima_idx = [ok[j] for j in range(1, len(ok) - 1)
                  if mag[ok[j]] > mag[ok[j - 1]] and mag[ok[j]] >= mag[ok[j + 1]]]
    below = {ok[j]: ok[j - 1] for j in range(1, len(ok))}
    above = {ok[j]: ok[j + 1] for j in range(len(ok) - 1)}
    around = [(below[i], i, above[i]) for i in maxima_idx]
    if refine and maxima_idx:
        peaks, damping, maxima, poles = _fit_resonances(rig, points, freqs, amplitude, around)
    else:
        poles = []
        peaks = [_grid_peaks(freqs[list(idx)], mag[list(idx)])[0] for idx in around]
        damping = [float('nan')] * len(peaks)
        maxima = list(peaks)
    return FrfResult(freqs, trans, recept, app, peaks, damping, maxima, poles,
                     _grid_peaks(freqs[ok], np.abs(recept[ok])), amplitude, exciter_stiffness,
                     [p.freq for p in points if not p.settled],
                     f'stepped sine, displacement-driven exciter through {exciter_stiffness:g} '
                     f'N/m, amplitude {amplitude:g} m, RK4 at <= {rig.dt_max * 1e3:g} ms and '
                     f'>= {rig.steps_per_cycle} steps per cycle, settle to '
                     f'{rig.settle_tol:g} between {rig.window_time:g} s windows; resonances '
                     f'by a rational-fraction fit (9 points across each maximum of |T|), '
                     f'settled points only',
                     settled)


def _fit_resonances(rig, points, freqs, amplitude, around):
    """Measure across each maximum, fit poles; each maximum's frequency and damping.

    ``around`` holds, per maximum of ``|T|``, the indexes of the settled points below it,
    at it and above it. Returns peaks, damping ratios, the frequencies of the largest
    measured ``|T|`` and the fitted poles.
    """
    extra = []
    for lo, _, hi in around:
        extra.extend(_measure_across(rig, points[lo], points[hi]))
    # fit over the band of the maxima (a factor 2.5 either side): far points carry
    # little about the modes and their small errors would pull the fit
    lo_f, hi_f = freqs[around[0][1]] / 2.5, freqs[around[-1][1]] * 2.5
    allp = sorted([p for p in points + extra if p.settled and lo_f <= p.freq <= hi_f],
                  key=lambda p: p.freq)
    fa = np.array([p.freq for p in allp])
    ta = np.array([p.head for p in allp]) / (-1j * amplitude)
    # one pole pair per maximum; one more only if a maximum finds no pole (an extra
    # pair otherwise fits the measurement's residual transients, not a mode)
    for n_modes in (len(around), len(around) + 1):
        poles = [(fn, z) for fn, z in fit_poles(fa, ta, n_modes)
                 if freqs[0] <= fn <= freqs[-1] and 1e-6 < z < 0.5]
        peaks, damping, maxima = [], [], []
        for lo, _, hi in around:
            fn, z, fmax = _pole_at_maximum(poles, allp, freqs[lo], freqs[hi])
            peaks.append(fn)
            damping.append(z)
            maxima.append(fmax)
        if all(math.isfinite(z) for z in damping):
            break
    return peaks, damping, maxima, poles


def _pole_at_maximum(poles, allp, f_lo, f_hi):
    """Return the pole nearest the largest measured ``|T|`` in [f_lo, f_hi], and that max.

    No pole within a factor 1.3 of the band: the maximum itself, damping NaN.
    """
    near = [p for p in allp if f_lo <= p.freq <= f_hi]
    fmax = max(near, key=lambda p: abs(p.head)).freq
    cand = [(abs(math.log(fn / fmax)), fn, z) for fn, z in poles
            if f_lo / 1.3 <= fn <= f_hi * 1.3]
    if cand:
        _, fn, z = min(cand)
    else:
        fn, z = fmax, float('nan')
    return fn, z, fmax


def head_vector(model, n: int) -> np.ndarray:
    """Return the head's row ``e_h`` in the linearised coordinates.

    Read off the model (``head`` of each unit state less ``head`` of the zero state),
    for a state laid out as ``[q, q']`` with the ``n`` linearised coordinates first;
    anything else raises ValueError.
    """
    if model.n_state != 2 * n:
        raise ValueError(f'{model.name or type(model).__name__}: state of length '
                         f'{model.n_state} is not [q, dq] of the {n} linearised coordinates')
    e = np.eye(model.n_state)
    zero = model.head(np.zeros(model.n_state))[0]
    return np.array([model.head(e[i])[0] - zero for i in range(n)])


def linear_peaks(model=None, exciter_stiffness: float = DEFAULT_EXCITER_STIFFNESS, *,
                 mck=None, head=None) -> list[float]:
    """Return the undamped eigenfrequencies (Hz) of ``linearise()`` plus the exciter.

    ``linearise()`` is what ``panto modes`` uses (``linear_mck()`` for a linear model).
    The exciter spring acts on the head: ``K + k_e e_h e_h^T``. ``mck`` and ``head``
    (the vector ``e_h``) may be given instead of a model. These are the reference the
    time-domain resonances must meet.
    """
    if mck is None:
        lin = getattr(model, 'linearise', model.linear_mck)
        mck = lin()
        if mck is None:
            raise ValueError(f'{model.name or type(model).__name__} has no linearisation')
    m, _, k = (np.asarray(a, dtype=float) for a in mck)
    if head is None:
        head = head_vector(model, m.shape[0])
    k = k + exciter_stiffness * np.outer(head, head)
    ev = np.linalg.eigvals(np.linalg.solve(m, k))
    ev = np.sort(ev.real[ev.real > 0])
    return [float(math.sqrt(v) / (2.0 * math.pi)) for v in ev]
