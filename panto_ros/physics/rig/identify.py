"""Identification of the actuator's delay, natural frequency and damping.

The model is the one the compensation inverts (:mod:`.actuator`): the command, held
between samples, delayed by tau, through ``w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)``. For a
held input and a delay tau = (d + f) dt (d whole samples, 0 <= f < 1), the exact
sampled response is the modified z-transform of that system:

    x_k+1 = Phi x_k + Gamma_a u_k-d-1 + Gamma_b u_k-d

with Phi = exp(A dt), Gamma_b = int_0^(1-f)dt exp(A s) ds B and Gamma_a =
exp(A (1-f) dt) int_0^(f dt) exp(A s) ds B; its output is a second-order IIR filter of
the command (scipy.signal.lfilter), so one model evaluation costs microseconds.
The fit minimises the squared error between the simulated and the measured position
(least squares over w_n and zeta for each delay on a grid of half a sample, then a
bounded refinement of the delay around the best grid point). The record must start
at rest (the first position is taken as the initial state) and stay off the
actuator's saturations; a chirp or a step of a few millimetres does.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


@dataclass
class Identified:
    """The fit and how well it explains the record."""

    delay: float         # s
    natural_hz: float    # Hz
    damping: float       # 1
    rms_error: float     # m, rms of (model - measured) position
    rms_signal: float    # m, rms of the measured motion about its start
    samples: int
    dt: float            # s, sample period of the record

    def as_dict(self) -> dict:
        """JSON-ready form (delay in s)."""
        return {'delay_s': self.delay, 'delay_ms': self.delay * 1e3,
                'natural_hz': self.natural_hz, 'damping': self.damping,
                'rms_error_m': self.rms_error, 'rms_signal_m': self.rms_signal,
                'fit_percent': 100.0 * (1.0 - self.rms_error / self.rms_signal)
                if self.rms_signal > 0 else float('nan'),
                'samples': self.samples, 'dt_s': self.dt}


def _gammas(omega: float, zeta: float, dt: float, frac: float):
    from scipy.linalg import expm
    A = np.array([[0.0, 1.0], [-omega ** 2, -2.0 * zeta * omega]])
    B = np.array([0.0, omega ** 2])

    def phi_gamma(h):
        M = np.zeros((3, 3))
        M[:2, :2] = A
        M[:2, 2] = B
        E = expm(M * h)
        return E[:2, :2], E[:2, 2]
    phi, _ = phi_gamma(dt)
    phi_b, gam_b = phi_gamma((1.0 - frac) * dt)
    _, gam_f = phi_gamma(frac * dt)
    gam_a = phi_b @ gam_f
    return phi, gam_a, gam_b


def response(u: np.ndarray, dt: float, delay: float, natural_hz: float, damping: float,
             y0: float | None = None) -> np.ndarray:
    """Return the sampled position response to the held command ``u`` (starts at rest at y0)."""
    from scipy.signal import lfilter
    u = np.asarray(u, dtype=float)
    y0 = float(u[0]) if y0 is None else float(y0)
    d = int(math.floor(delay / dt + 1e-9))
    frac = delay / dt - d
    phi, ga, gb = _gammas(2.0 * math.pi * natural_hz, damping, dt, frac)
    tr = phi[0, 0] + phi[1, 1]
    det = phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]
    # C adj(zI - Phi) Gamma = Gamma_1 z + (Phi_12 Gamma_2 - Phi_22 Gamma_1), C = [1, 0].
    cb = phi[0, 1] * gb[1] - phi[1, 1] * gb[0]
    ca = phi[0, 1] * ga[1] - phi[1, 1] * ga[0]
    b = np.zeros(d + 4)
    b[d + 1] += gb[0]
    b[d + 2] += cb + ga[0]
    b[d + 3] += ca
    a = np.array([1.0, -tr, det])
    return y0 + lfilter(b, a, u - y0)


def identify(u: np.ndarray, y: np.ndarray, dt: float, *, max_delay: float = 0.05,
             f_range: tuple[float, float] = (1.0, 500.0)) -> Identified:
    """Fit delay, natural frequency and damping to command ``u`` and position ``y``."""
    from scipy.optimize import least_squares, minimize_scalar
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f'command and position must be 1-D and of equal length, got '
                         f'{u.shape} and {y.shape}')
    if u.size < 50:
        raise ValueError(f'{u.size} samples are too few to identify anything (>= 50)')
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError('the record holds NaN or inf')
    y0 = float(y[0])
    signal = float(np.sqrt(np.mean((y - y0) ** 2)))
    if signal == 0.0:
        raise ValueError('the actuator did not move: no excitation in the record')
    lo, hi = f_range

    def fit(delay, start):
        def res(p):
            return response(u, dt, delay, p[0], p[1], y0) - y
        r = least_squares(res, start, bounds=([lo, 0.05], [hi, 5.0]), x_scale=[10.0, 0.1])
        return r.cost, r.x

    best = None
    start = np.array([30.0, 0.7])
    for delay in np.arange(0.0, max_delay + 1e-12, dt / 2):
        cost, x = fit(delay, start)
        if best is None or cost < best[0]:
            best = (cost, delay, x)
    _, d0, x0 = best
    holder = {}

    def cost_of(delay):
        c, x = fit(delay, x0)
        holder[delay] = x
        return c
    ref = minimize_scalar(cost_of, bounds=(max(0.0, d0 - dt / 2), d0 + dt / 2),
                          method='bounded', options={'xatol': dt / 1000})
    delay = float(ref.x)
    x = holder.get(delay)
    if x is None:
        _, x = fit(delay, x0)
    err = response(u, dt, delay, x[0], x[1], y0) - y
    return Identified(delay=delay, natural_hz=float(x[0]), damping=float(x[1]),
                      rms_error=float(np.sqrt(np.mean(err ** 2))), rms_signal=signal,
                      samples=int(u.size), dt=float(dt))


def chirp(dt: float, duration: float, *, amplitude: float = 0.003, f0: float = 0.5,
          f1: float = 60.0, rest: float = 0.2, base: float = 0.0) -> np.ndarray:
    """Return a linear chirp command (m) about ``base``, with ``rest`` s at rest at each end."""
    n_rest = int(round(rest / dt))
    n = int(round(duration / dt))
    t = np.arange(n) * dt
    phase = 2.0 * math.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t ** 2)
    # Half-cosine fade in and out so the record starts and ends at rest.
    fade = np.minimum(1.0, np.minimum(t, duration - t) / min(0.1, duration / 4))
    body = amplitude * np.sin(phase) * np.clip(fade, 0.0, 1.0)
    return base + np.concatenate([np.zeros(n_rest), body, np.zeros(n_rest)])


def steps(dt: float, *, amplitude: float = 0.005, hold: float = 0.15, count: int = 4,
          base: float = 0.0) -> np.ndarray:
    """Alternating steps (m) about ``base``: rest, +a, rest, -a, ... each ``hold`` s."""
    n = int(round(hold / dt))
    parts = [np.zeros(n)]
    for i in range(count):
        parts.append(np.full(n, amplitude if i % 2 == 0 else -amplitude))
        parts.append(np.zeros(n))
    return base + np.concatenate(parts)
