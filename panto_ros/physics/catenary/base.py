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
from dataclasses import dataclass, field
import math


@dataclass
class LineGeometry:
    """Static geometry for tools: span boundaries (supports) and dropper positions (m).

    A finite line lists all of them over ``length``. An endless line (``period`` set)
    lists one section, [0, period], which repeats along the track without end; use
    :func:`geometry_around` for the supports and droppers near a position.
    """

    supports: list[float] = field(default_factory=list)
    droppers: list[float] = field(default_factory=list)
    length: float = 0.0
    nominal_height: float = 5.3
    period: float | None = None

    @property
    def endless(self) -> bool:
        """Whether the section repeats without end."""
        return self.period is not None

    def as_dict(self) -> dict:
        """Return the JSON-safe form: supports, droppers, length, nominal height.

        An endless line adds ``period`` and ``endless: true`` (the lists are then one
        section and ``length`` is the section's).
        """
        out = {'supports': [float(x) for x in self.supports],
               'droppers': [float(x) for x in self.droppers],
               'length': float(self.length), 'nominal_height': float(self.nominal_height)}
        if self.period is not None:
            out.update(period=float(self.period), endless=True)
        return out


def read_line(p) -> bool:
    """Read a config's optional ``line`` section; return whether its spans repeat.

    ``line: {repeat: true}`` makes the configured spans one section of an endless line
    (``Catenary.length`` is then infinite); the default is the finite line as configured.
    """
    if not p.has('line'):
        return False
    sec = p.section('line')
    repeat = sec.boolean('repeat', False)
    sec.done()
    return repeat


def geometry_around(geo: LineGeometry, x: float, before: float,
                    after: float) -> LineGeometry:
    """Return the supports and droppers in [x - before, x + after] (m, track positions).

    Works for finite lines (a cut of the listed geometry) and for endless ones (the
    section tiled over the range); the result is a finite geometry from the range's
    start, with absolute positions.
    """
    lo, hi = x - before, x + after
    if not hi >= lo:
        raise ValueError(f'empty range [{lo:g}, {hi:g}] m')
    if geo.period is None:
        sup = [s for s in geo.supports if lo <= s <= hi]
        drp = [d for d in geo.droppers if lo <= d <= hi]
    else:
        p = float(geo.period)
        k0, k1 = math.floor(lo / p), math.ceil(hi / p)
        one_s = [s for s in geo.supports if s < p - 1e-9]
        sup = [k * p + s for k in range(k0, k1 + 1) for s in one_s if lo <= k * p + s <= hi]
        drp = [k * p + d for k in range(k0, k1 + 1) for d in geo.droppers
               if lo <= k * p + d <= hi]
    return LineGeometry(supports=sup, droppers=drp, length=hi - lo,
                        nominal_height=geo.nominal_height)


class Catenary(abc.ABC):
    """A contact-line model advanced in lockstep with the pantograph."""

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
