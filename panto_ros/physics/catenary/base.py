"""The interface every catenary (contact line) model implements.

The catenary is advanced by the contact force at the moving contact point and reports
the contact-wire height and vertical velocity there. Heights are displacements from
the nominal contact-wire height (m, z up); ``x`` is the train position along the track
(m), measured from the start of the line. A model holds its own state.

The coupled step (``panto_ros.physics.simulation``) is partitioned so the same values
cross DDS in the HIL loop: the pantograph is advanced from t_n to t_n+1 against the wire
state at t_n (extrapolated linearly), then the catenary is advanced from t_n to t_n+1
under the contact force computed at t_n+1 held over the step.
"""

from __future__ import annotations

import abc
import bisect
from dataclasses import dataclass, field
import math

from panto_ros.physics.params import ConfigError, ParamReader


@dataclass
class LineGeometry:
    """Static geometry for tools: span boundaries (supports) and dropper positions (m).

    A finite line lists all of them over ``length``. An endless line (``period`` set)
    lists one section, [0, period], which repeats along the track without end; use
    :func:`geometry_around` for the supports and droppers near a position.

    A line of several sections (``line.sections``) also lists them in ``sections``,
    in track order, each a mapping with ``name``, ``start`` and ``end`` (m, from the
    line's start; of an endless line, in its first period) plus what the model adds
    (e.g. ``span``, ``n_spans``); a line of one section leaves it empty.

    A line whose tension sections overlap (``line.overlap``, two contact wires side by
    side) lists the overlaps in ``overlaps``, each with ``start`` and ``end`` (m) and
    ``spans``; its sections' extents then overlap there.
    """

    supports: list[float] = field(default_factory=list)
    droppers: list[float] = field(default_factory=list)
    length: float = 0.0
    nominal_height: float = 5.3
    period: float | None = None
    sections: list[dict] = field(default_factory=list)
    overlaps: list[dict] = field(default_factory=list)

    @property
    def endless(self) -> bool:
        """Whether the section repeats without end."""
        return self.period is not None

    def as_dict(self) -> dict:
        """Return the JSON-safe form: supports, droppers, length, nominal height.

        An endless line adds ``period`` and ``endless: true`` (the lists are then one
        section and ``length`` is the section's); a line of sections adds ``sections``.
        """
        out = {'supports': [float(x) for x in self.supports],
               'droppers': [float(x) for x in self.droppers],
               'length': float(self.length), 'nominal_height': float(self.nominal_height)}
        if self.period is not None:
            out.update(period=float(self.period), endless=True)
        if self.sections:
            out['sections'] = [dict(s) for s in self.sections]
        if self.overlaps:
            out['overlaps'] = [dict(o) for o in self.overlaps]
        return out


#: Parameters that describe the whole line, not one of its sections.
LINE_WIDE = ('line', 'evaluation_spans', 'nominal_height', 'irregularity', 'window')


def _merge(base: dict, over: dict) -> dict:
    """Return ``base`` with ``over`` laid on it: mappings merge, other values replace."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(
            base.get(k), dict) else v
    return out


def read_sections(p: ParamReader) -> tuple[bool, list[tuple[str, ParamReader]] | None]:
    """Read ``line``: whether it repeats, and the parameters of each of its sections.

    ``line: {sections: [{...}, {...}]}`` makes the line a sequence of sections that
    follow each other along the track (and repeat as a whole with ``repeat: true``).
    Each section is the config's own parameters with the section's keys laid over them
    (nested mappings merge key by key); ``name`` names it. The keys of ``LINE_WIDE``
    belong to the whole line and may not be set per section. Returns the sections as
    (name, reader) in track order, or None for a line of one section; the model reads
    each reader as it reads its own parameters, so a bad key names the section.
    """
    if not p.has('line'):
        return False, None
    sec = p.section('line')
    repeat = sec.boolean('repeat', False)
    out = None
    if sec.has('sections'):
        items = sec.sections('sections')
        if not items:
            raise ConfigError(f'{sec.where}: sections must list at least one section')
        base = {k: v for k, v in p.data.items() if k not in LINE_WIDE}
        out = []
        for i, item in enumerate(items):
            name = item.string('name', f'section {i + 1}')
            over = {k: v for k, v in item.data.items() if k != 'name'}
            wide = sorted(set(over) & set(LINE_WIDE))
            if wide:
                raise ConfigError(f'{item.where}: {wide} belong to the whole line, not to '
                                  'one section; set them beside line:')
            out.append((name, ParamReader(_merge(base, over), item.where)))
    sec.done()
    return repeat, out


class SectionTable:
    """Where a track position lies on a line of sections of the given lengths (m).

    The sections follow each other from 0; with ``repeat`` the sequence repeats without
    end (period: the sum of the lengths), otherwise a position past the end lies in the
    last section.
    """

    def __init__(self, lengths, repeat: bool):
        self.lengths = [float(v) for v in lengths]
        if not self.lengths or min(self.lengths) <= 0:
            raise ValueError(f'section lengths must be > 0, got {self.lengths}')
        self.starts = [0.0]
        for v in self.lengths[:-1]:
            self.starts.append(self.starts[-1] + v)
        self.period = self.starts[-1] + self.lengths[-1]
        self.repeat = bool(repeat)

    def locate(self, x: float) -> tuple[int, float]:
        """Return the section index at track position ``x`` and ``x`` from its start."""
        xm = x % self.period if self.repeat else x
        i = min(max(bisect.bisect_right(self.starts, xm) - 1, 0), len(self.starts) - 1)
        return i, xm - self.starts[i]


def geometry_around(geo: LineGeometry, x: float, before: float,
                    after: float) -> LineGeometry:
    """Return the supports and droppers in [x - before, x + after] (m, track positions).

    Works for finite lines (a cut of the listed geometry) and for endless ones (the
    section tiled over the range); the result is a finite geometry from the range's
    start, with absolute positions. Sections that overlap the range are kept whole.
    """
    lo, hi = x - before, x + after
    if not hi >= lo:
        raise ValueError(f'empty range [{lo:g}, {hi:g}] m')
    if geo.period is None:
        sup = [s for s in geo.supports if lo <= s <= hi]
        drp = [d for d in geo.droppers if lo <= d <= hi]
        secs = [dict(s) for s in geo.sections if s['end'] >= lo and s['start'] <= hi]
        ovs = [dict(o) for o in geo.overlaps if o['end'] >= lo and o['start'] <= hi]
    else:
        p = float(geo.period)
        k0, k1 = math.floor(lo / p), math.ceil(hi / p)
        one_s = [s for s in geo.supports if s < p - 1e-9]
        sup = [k * p + s for k in range(k0, k1 + 1) for s in one_s if lo <= k * p + s <= hi]
        drp = [k * p + d for k in range(k0, k1 + 1) for d in geo.droppers
               if lo <= k * p + d <= hi]
        secs = [dict(s, start=k * p + s['start'], end=k * p + s['end'])
                for k in range(k0, k1 + 1) for s in geo.sections
                if k * p + s['end'] >= lo and k * p + s['start'] <= hi]
        ovs = [dict(o, start=k * p + o['start'], end=k * p + o['end'])
               for k in range(k0, k1 + 1) for o in geo.overlaps
               if k * p + o['end'] >= lo and k * p + o['start'] <= hi]
    return LineGeometry(supports=sup, droppers=drp, length=hi - lo,
                        nominal_height=geo.nominal_height, sections=secs, overlaps=ovs)


class Catenary(abc.ABC):
    """A contact-line model advanced in lockstep with the pantograph."""

    #: The model keeps its whole state in attributes it reassigns at each step (never
    #: updates in place), so a shallow copy of ``vars()`` is a snapshot: the rig
    #: bridge's shadow line (compensation.LinePredictor) predicts on it and restores it.
    SHALLOW_SNAPSHOT = False

    name: str = ''
    #: Whether the line takes several contact points (reset_multi/step_multi/wires).
    multi_contact: bool = False

    @property
    @abc.abstractmethod
    def length(self) -> float:
        """Length of the line the train can run over (m)."""

    @abc.abstractmethod
    def geometry(self) -> LineGeometry:
        """Supports and droppers along the line."""

    @abc.abstractmethod
    def reset(self, x0: float, static_force: float) -> None:
        """Put the line in its static equilibrium under ``static_force`` (N) at ``x0`` (m)."""

    @abc.abstractmethod
    def wire(self) -> tuple[float, float]:
        """Contact-wire height (m) and vertical velocity (m/s) at the current contact point."""

    @abc.abstractmethod
    def step(self, dt: float, x_next: float, force: float) -> None:
        """Advance by ``dt`` while the contact point moves to ``x_next`` under ``force`` (N)."""

    def evaluation_window(self) -> tuple[float, float] | None:
        """Track positions (m) the standard evaluates over, or None for the whole run."""
        return None

    def prepare(self, dt: float) -> None:
        """Do the one-off work of stepping by ``dt`` now, so no tick pays for it.

        Called by ``CatenarySide.start`` before the first tick (factorisations, cached
        responses); models with nothing to prepare keep this no-op.
        """
        return None

    def predict_ahead(self, dt: float, xs) -> bool:
        """Do now the part of the next step that needs no force; whether anything was done.

        A node calls it once a tick is answered, with the next step's contact points
        ``xs`` (m): the work then leaves the loop's path (the pantograph waits only for
        the part the force enters). The next ``step`` gives the same result to the bit
        either way. Models with no such part keep this no-op.
        """
        return False

    # -------------------------------------------------------- several contact points
    # Lines that couple N pantographs override these three; the defaults serve one.
    def reset_multi(self, xs, static_forces) -> None:
        """Put the line in static equilibrium under ``static_forces[i]`` (N) at ``xs[i]`` (m)."""
        if len(xs) != 1:
            raise ValueError(f'{type(self).__name__} takes one contact point, got {len(xs)}')
        self.reset(float(xs[0]), float(static_forces[0]))

    def wires(self) -> list[tuple[float, float]]:
        """Wire height and rate at every contact point, in the order of ``reset_multi``."""
        return [self.wire()]

    def step_multi(self, dt: float, xs, forces) -> None:
        """Advance by ``dt`` while contact point i moves to ``xs[i]`` under ``forces[i]``."""
        if len(xs) != 1:
            raise ValueError(f'{type(self).__name__} takes one contact point, got {len(xs)}')
        self.step(dt, float(xs[0]), float(forces[0]))
