"""Geometry deviation of a contact line: the line as built against its design.

Song, Jiang, Navik and Ronnquist (2021, Railway Engineering Science 29(4) 350-361,
https://doi.org/10.1007/s40534-021-00251-0) measured the contact wire of Norwegian
lines and found its vertical deviation described by a power spectral density and its
longitudinal (dropper position) one by a Gaussian; Monte Carlo samples of both spread
the contact force widely. This module turns such a description into numbers along the
track, from a seed:

- a vertical deviation of the contact wire, dz(x) (m, up): a random profile of a stated
  one-sided PSD by the spectral representation (a sum of cosines of random phases), or
  a table of measured heights, interpolated;
- a dropper-length error per dropper (m, longer: the wire hangs lower), Gaussian;
- a dropper-position error per dropper (m, along the track), Gaussian.

The finite-element line (:mod:`.fem`) applies them when it finds its static shape:
dz sets the contact wire's height at the points that hold it (droppers and steady
arms), the dropper errors change the droppers. Between the held points the wire hangs
as its statics give, so PSD content at wavelengths below twice the dropper interval
reaches the line only through its values at the droppers.

All three are functions of the track: dz of the track position (a random profile is
defined at any x and repeats every ``RandomProfile.period``), the dropper errors of the
dropper's place in track order (the i-th dropper from the line's start takes the i-th
number of its stream). So the moving window (:mod:`.window`) takes the same line as the
finite one over the spans it holds, whatever span it starts at
(:meth:`Deviation.on_track`).

The three random parts draw from independent streams of one seed, so a seed gives the
same line every time and adding one part does not change the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from panto_ros.physics.params import ConfigError, ParamReader


class InfeasibleDeviation(ConfigError):
    """A drawn deviation gives a line the FE model cannot build (a dropper slack at rest).

    A property of the draw, not of the files: a Monte Carlo study counts such seeds
    instead of stopping at them.
    """


#: Seed streams of the random parts (numpy SeedSequence spawn keys).
_STREAM_VERTICAL, _STREAM_LENGTH, _STREAM_POSITION = 0, 1, 2
PSD_FORMS = ('power_law', 'table')


class PowerLawPSD:
    """One-sided PSD S(f) = C f^-p over [f_lo, f_hi] (f in cycles/m, S in m^2 m).

    C is set so that the variance over the band, the integral of S, is ``rms``^2.
    """

    def __init__(self, rms: float, exponent: float, f_lo: float, f_hi: float):
        self.rms, self.exponent = float(rms), float(exponent)
        self.f_lo, self.f_hi = float(f_lo), float(f_hi)
        p = self.exponent
        if abs(p - 1.0) < 1e-12:
            integral = math.log(self.f_hi / self.f_lo)
        else:
            integral = (self.f_hi ** (1 - p) - self.f_lo ** (1 - p)) / (1 - p)
        self.c = self.rms ** 2 / integral

    def __call__(self, f) -> np.ndarray:
        """Return S(f) (m^2 m); zero outside the band."""
        f = np.asarray(f, dtype=float)
        inside = (f >= self.f_lo) & (f <= self.f_hi)
        return np.where(inside, self.c * np.maximum(f, self.f_lo) ** -self.exponent, 0.0)

    def integral(self, a, b) -> np.ndarray:
        """Return the integral of S from ``a`` to ``b`` (clipped to the band, m^2)."""
        a = np.clip(np.asarray(a, dtype=float), self.f_lo, self.f_hi)
        b = np.clip(np.asarray(b, dtype=float), self.f_lo, self.f_hi)
        p = self.exponent
        if abs(p - 1.0) < 1e-12:
            return self.c * np.log(b / a)
        return self.c * (b ** (1 - p) - a ** (1 - p)) / (1 - p)

    def variance(self) -> float:
        """Return the integral of S over the band (m^2)."""
        return self.rms ** 2


class TablePSD:
    """A tabulated one-sided PSD (measured), interpolated log-log between its points."""

    def __init__(self, frequency, density):
        self.f = np.asarray(frequency, dtype=float)
        self.s = np.asarray(density, dtype=float)
        self.f_lo, self.f_hi = float(self.f[0]), float(self.f[-1])
        # The cumulative integral on a fine log grid, for the bins' integrals.
        self._grid = np.geomspace(self.f_lo, self.f_hi, 20001)
        g = self(self._grid)
        self._cum = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1])
                                                     * np.diff(self._grid))])

    def __call__(self, f) -> np.ndarray:
        """Return S(f) (m^2 m); zero outside the table."""
        f = np.asarray(f, dtype=float)
        inside = (f >= self.f_lo) & (f <= self.f_hi)
        fc = np.clip(f, self.f_lo, self.f_hi)
        out = np.exp(np.interp(np.log(fc), np.log(self.f), np.log(self.s)))
        return np.where(inside, out, 0.0)

    def integral(self, a, b) -> np.ndarray:
        """Return the integral of S from ``a`` to ``b`` (clipped to the table, m^2)."""
        return (np.interp(b, self._grid, self._cum) - np.interp(a, self._grid, self._cum))

    def variance(self) -> float:
        """Return the integral of the interpolated S over the table (m^2)."""
        return float(self._cum[-1])


class RandomProfile:
    """A seeded random profile of a PSD: z(x) = sum_k a_k cos(2 pi f_k x + phi_k).

    The spectral representation (Shinozuka and Deodatis, Appl. Mech. Rev. 44(4), 1991):
    the band cut into bins [k df, (k + 1) df] with df = band / ``components`` (one more
    bin when the band's edges are not multiples of df), one cosine at each bin's centre
    f_k with a_k^2 / 2 the integral of S over the bin's part in the band (about
    S(f_k) df), phases uniform on [0, 2 pi). So the variance, sum a_k^2 / 2, is the
    PSD's over the band exactly; each f_k is an odd multiple of df / 2, so the profile
    repeats every 2 / df (m, ``period``) and over one period its mean square is that
    variance too.
    """

    def __init__(self, psd, seed: int, components: int = 2048):
        self.df = (psd.f_hi - psd.f_lo) / int(components)
        k0 = math.floor(psd.f_lo / self.df + 1e-9)
        k1 = math.ceil(psd.f_hi / self.df - 1e-9)
        k = np.arange(k0, k1)
        self.m = 2 * k + 1                            # f_k = m_k df / 2, m_k odd
        self.f = 0.5 * self.df * self.m
        power = psd.integral(k * self.df, (k + 1) * self.df)
        self.amplitude = np.sqrt(2.0 * np.maximum(power, 0.0))
        n = self.m.size
        rng = np.random.default_rng(np.random.SeedSequence(int(seed),
                                                           spawn_key=(_STREAM_VERTICAL,)))
        self.phase = rng.uniform(0.0, 2.0 * math.pi, n)
        self.period = 2.0 / self.df

    def variance(self) -> float:
        """Return the profile's variance, sum a_k^2 / 2 (m^2)."""
        return float(0.5 * np.sum(self.amplitude ** 2))

    def __call__(self, x) -> np.ndarray:
        """Return z (m) at track positions ``x`` (m)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        out = np.empty(x.size)
        w = 2.0 * math.pi * self.f
        for i in range(0, x.size, 256):    # bounded memory for long lines
            arg = np.outer(x[i:i + 256], w) + self.phase
            out[i:i + 256] = np.cos(arg) @ self.amplitude
        return out


class TableProfile:
    """Measured deviations dz (m) at track positions x (m), linear between them."""

    def __init__(self, x, dz, where: str = 'heights'):
        self.x = np.asarray(x, dtype=float)
        self.dz = np.asarray(dz, dtype=float)
        self.where = where

    def __call__(self, x) -> np.ndarray:
        """Return dz (m) at ``x``; a position outside the table is an error."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        lo, hi = self.x[0], self.x[-1]
        out = (x < lo - 1e-9) | (x > hi + 1e-9)
        if out.any():
            bad = x[out]
            raise ConfigError(f'{self.where}: the measured heights cover {lo:g}-{hi:g} m; the '
                              f'line holds its contact wire up to {bad.min():g}-{bad.max():g} m '
                              'outside them: measure the whole line or shorten it')
        return np.interp(x, self.x, self.dz)

    def extent(self) -> tuple[float, float]:
        """Return the track positions (m) the table covers, first and last."""
        return float(self.x[0]), float(self.x[-1])


class TrackDraws:
    """Standard normals of one stream of a seed, the i-th for the track's i-th dropper.

    Drawn as far along the track as asked and kept: the values are those one draw of
    as many numbers gives (numpy's Generator fills in order), so the finite line's
    errors, drawn at once, are the first ones here.
    """

    def __init__(self, seed: int, stream: int):
        self._rng = np.random.default_rng(np.random.SeedSequence(int(seed),
                                                                 spawn_key=(stream,)))
        self._values = np.zeros(0)

    def take(self, first: int, n: int) -> np.ndarray:
        """Return the numbers of droppers ``first``..``first + n - 1`` (a copy)."""
        end = int(first) + int(n)
        have = self._values.size
        if end > have:
            more = max(end - have, have, 1024)
            self._values = np.concatenate([self._values, self._rng.standard_normal(more)])
        return self._values[int(first):end].copy()


@dataclass
class Deviation:
    """A line's geometry deviation: what the FE line applies when it builds itself.

    ``vertical`` maps track positions (m) to the contact wire's deviation (m, up) or is
    None; ``length_error`` and ``position_error`` are the Gaussian standard deviations
    (m) of the dropper lengths and positions; ``seed`` draws them.
    """

    vertical: object = None
    length_error: float = 0.0
    position_error: float = 0.0
    seed: int | None = None
    name: str = ''
    where: str = 'deviation'
    _track: dict = field(default_factory=dict, repr=False, compare=False)

    def heights(self, x) -> np.ndarray:
        """Return the contact wire's deviation (m, up) at track positions ``x`` (m)."""
        x = np.asarray(x, dtype=float)
        if self.vertical is None:
            return np.zeros(x.shape)
        return self.vertical(x).reshape(x.shape)

    def dropper_length_errors(self, n: int, first: int = 0) -> np.ndarray:
        """Return the length errors (m, longer positive) of ``n`` droppers in track order.

        ``first`` is the track index of the first of them (a window's, see
        :meth:`on_track`); 0, the line's own from its start.
        """
        return self.track_errors(_STREAM_LENGTH, self.length_error, first, n)

    def dropper_positions(self, span_droppers: list, first: int = 0) -> list:
        """Return the per-span dropper positions (m from each span's support), shifted.

        The shifts are drawn in track order, from the track's dropper ``first``; the FE
        line checks that every dropper stays inside its span and in order, and names the
        one that does not.
        """
        if not self.position_error:
            return list(span_droppers)
        n = sum(len(p) for p in span_droppers)
        return _shifted(span_droppers,
                        self.track_errors(_STREAM_POSITION, self.position_error, first, n))

    def extent(self) -> tuple[float, float]:
        """Return the track positions (m) where the vertical deviation is defined."""
        if hasattr(self.vertical, 'extent'):
            return self.vertical.extent()
        return -math.inf, math.inf

    def track_errors(self, stream: int, sigma: float, first: int, n: int) -> np.ndarray:
        """Return ``sigma`` times the normals of droppers ``first``.. of the track."""
        draws = self._track.get(stream)
        if draws is None:
            draws = self._track[stream] = TrackDraws(int(self.seed or 0), stream)
        return sigma * draws.take(first, n)

    def on_track(self, offset: float, first_dropper: int) -> 'TrackDeviation':
        """Return this deviation as a line that starts ``offset`` m along the track sees it.

        ``first_dropper`` is the track index (from 0 at the line's start) of that line's
        first dropper. What :class:`.window.MovingWindowFem` gives each window's model.
        """
        return TrackDeviation(self, offset, first_dropper)

    @property
    def random(self) -> bool:
        """Whether any part is drawn from the seed."""
        return isinstance(self.vertical, RandomProfile) or bool(
            self.length_error) or bool(self.position_error)


def _shifted(span_droppers: list, shift: np.ndarray) -> list:
    """Return the per-span dropper positions moved by ``shift`` (m), in track order."""
    out, i = [], 0
    for pos in span_droppers:
        pos = np.asarray(pos, dtype=float)
        out.append(pos + shift[i:i + pos.size])
        i += pos.size
    return out


class TrackDeviation:
    """A :class:`Deviation` seen by a line that starts part way along the track.

    Its x = 0 is the track's ``offset`` (m) and its first dropper the track's
    ``first_dropper``: the heights are the track's at x + ``offset``, the dropper errors
    the track's droppers' (:meth:`Deviation.track_errors`). Same interface as
    :class:`Deviation` for :class:`.fem_assembly.FemLine`.
    """

    def __init__(self, track: Deviation, offset: float, first_dropper: int):
        self.track = track
        self.offset = float(offset)
        self.first_dropper = int(first_dropper)
        self.vertical = track.vertical
        self.length_error = track.length_error
        self.position_error = track.position_error
        self.seed, self.name, self.where = track.seed, track.name, track.where

    def heights(self, x) -> np.ndarray:
        """Return the contact wire's deviation (m, up) at this line's positions ``x`` (m)."""
        x = np.asarray(x, dtype=float)
        return self.track.heights(x + self.offset)

    def dropper_length_errors(self, n: int) -> np.ndarray:
        """Return the length errors (m) of this line's ``n`` droppers, the track's."""
        return self.track.dropper_length_errors(n, self.first_dropper)

    def dropper_positions(self, span_droppers: list) -> list:
        """Return this line's per-span dropper positions with the track's shifts."""
        return self.track.dropper_positions(span_droppers, self.first_dropper)

    @property
    def random(self) -> bool:
        """Whether any part is drawn from the seed."""
        return self.track.random


def from_spec(spec: dict, seed: int | None, where: str = 'deviation', name: str = '',
              heights: tuple | None = None) -> Deviation:
    """Build a :class:`Deviation` from a parsed deviation file's mapping (see config/deviations).

    ``seed`` overrides the file's ``seed:``; a deviation with a random part needs one.
    ``heights`` is (x, dz) read by the caller from the file that ``vertical.heights.file``
    names (the physics core reads no files).
    """
    top = ParamReader(spec, where)
    top.string('source')
    top.string('description', '')
    file_seed = top.integer('seed', None, minimum=0) if top.has('seed') else None
    vertical = None
    if top.has('vertical'):
        v = top.section('vertical')
        if v.has('psd') == v.has('heights'):
            raise ConfigError(f"{v.where}: give exactly one of 'psd' (a random profile) and "
                              "'heights' (a table of measured heights)")
        if v.has('psd'):
            vertical = ('psd', _read_psd(v.section('psd')))
        else:
            vertical = ('heights', _read_heights(v.section('heights'), heights))
        v.done()
    length_error = position_error = 0.0
    if top.has('droppers'):
        d = top.section('droppers')
        length_error = d.number('length_error', 0.0, nonneg=True)
        position_error = d.number('position_error', 0.0, nonneg=True)
        d.done()
    top.done()
    use_seed = seed if seed is not None else file_seed
    if use_seed is not None and use_seed < 0:
        raise ConfigError(f'{where}: seed must be >= 0, got {use_seed}')
    profile = None
    if vertical is not None and vertical[0] == 'psd':
        psd, components = vertical[1]
        if use_seed is None:
            raise ConfigError(f'{where}: a random profile needs a seed (--seed N or seed: in '
                              'the file)')
        profile = RandomProfile(psd, use_seed, components)
    elif vertical is not None:
        profile = vertical[1]
    if (length_error or position_error) and use_seed is None:
        raise ConfigError(f'{where}: random dropper errors need a seed (--seed N or seed: '
                          'in the file)')
    return Deviation(vertical=profile, length_error=length_error,
                     position_error=position_error, seed=use_seed, name=name, where=where)


def _read_psd(p: ParamReader):
    form = p.string('form', choices=PSD_FORMS)
    components = p.integer('components', 2048, minimum=8, maximum=1 << 16)
    if form == 'power_law':
        rms = p.number('rms', nonneg=True)
        exponent = p.number('exponent', minimum=0.0, maximum=6.0)
        band = p.vector('wavelengths', length=2, positive=True)
        if not band[0] < band[1]:
            raise ConfigError(f"{p.where}: 'wavelengths' must be [shortest, longest] m, got "
                              f'{band.tolist()}')
        p.done()
        return PowerLawPSD(rms, exponent, 1.0 / band[1], 1.0 / band[0]), components
    f = p.vector('frequency', positive=True)
    s = p.vector('density', positive=True)
    p.done()
    if f.size < 2 or f.size != s.size:
        raise ConfigError(f"{p.where}: 'frequency' (1/m) and 'density' (m^2 m) must be lists "
                          f'of the same length >= 2, got {f.size} and {s.size}')
    if np.any(np.diff(f) <= 0):
        raise ConfigError(f"{p.where}: 'frequency' must increase, got {f.tolist()}")
    return TablePSD(f, s), components


def _read_heights(h: ParamReader, table: tuple | None) -> TableProfile:
    if h.has('file'):
        h.string('file')
        if table is None:
            raise ConfigError(f'{h.where}: file given but not read (load the deviation through '
                              'panto_ros.config.load_deviation)')
        x, dz = (np.asarray(a, dtype=float) for a in table)
        where = f"{h.where}: file {h.data['file']}"
    else:
        x, dz = h.vector('x'), h.vector('dz')
        where = h.where
    h.done()
    if x.size < 2 or x.size != dz.size:
        raise ConfigError(f'{where}: x (m) and dz (m) must have the same length >= 2, got '
                          f'{x.size} and {dz.size}')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(dz))):
        raise ConfigError(f'{where}: x and dz must be finite numbers')
    if np.any(np.diff(x) <= 0):
        i = int(np.flatnonzero(np.diff(x) <= 0)[0])
        raise ConfigError(f'{where}: x must increase; x[{i + 1}] = {x[i + 1]:g} m follows '
                          f'{x[i]:g} m')
    if np.abs(dz).max() > 0.5:
        raise ConfigError(f'{where}: a deviation of {np.abs(dz).max():g} m is not a deviation '
                          'of a contact wire (more than 0.5 m); dz is in metres')
    return TableProfile(x, dz, where)
