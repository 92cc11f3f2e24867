"""Finite-element catenary of any length: a window of spans that moves with the pantographs.

The line is a section of identical spans (the EN 50318 line's), either as configured
(finite, anchored at both ends) or repeated without end (``line.repeat``). Only a
window of spans around the contact points is modelled, with :class:`.fem.FemCatenary`
on a mesh of the window; where the window's end is not the line's anchor it is open:
the support's springs, the wires' wave impedances sqrt(T rho) as end dashpots and a
mass-proportional damping layer over the outer spans, so the waves leave the window
with negligible reflection (the absorbing-boundary idea of the TU Wien real-time
catenary: Aschauer, Schirrer & Jakubek, "Realtime-capable FE-based railway catenary
emulation", 2016-2017, which uses moving coordinates; here the window jumps by whole
spans instead, so the mesh, the matrices and their factors never change).

Moving the window by whole spans keeps the state of the spans kept exactly: the span
geometry is periodic, so the shift is a relabelling of the degrees of freedom
(displacement, velocity and acceleration from the static shape, the droppers' slack
set); the span entering ahead starts at rest in its static shape, which the damping
layer ahead makes consistent (the layer leaves it almost at rest already).
test/physics/catenary/test_window.py measures the reflection against a fixed line long
enough that nothing comes back; docs/en50318.md gives the figures.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.catenary.base import Catenary, LineGeometry
from panto_ros.physics.catenary.fem import FemCatenary
from panto_ros.physics.params import ConfigError


class MovingWindowFem(Catenary):
    """The FE line of :mod:`.fem` on a window of spans that follows the contact points.

    ``line_kwargs`` are FemCatenary's keywords (one span section, ``n_spans`` spans);
    ``repeat`` makes the line endless. The window holds ``behind`` spans behind the
    rearmost contact point's span, ``ahead`` spans ahead of the leading one's, and
    ``absorber_spans`` damping-layer spans at each open end.
    """

    multi_contact = True

    def __init__(self, line_kwargs: dict, *, behind: int = 2, ahead: int = 3,
                 absorber_spans: int = 4, absorber_strength: float | None = None,
                 repeat: bool = False, name: str = '', where: str = 'fem'):
        if behind < 1 or ahead < 1:
            raise ConfigError(f'{where}: window.behind and window.ahead must be >= 1, got '
                              f'{behind} and {ahead}')
        if absorber_spans < 0:
            raise ConfigError(f'{where}: window.absorber_spans must be >= 0, '
                              f'got {absorber_spans}')
        self.name = name
        self.where = where
        self.kw = dict(line_kwargs)
        self.kw['name'] = name
        self.kw['where'] = where
        self.n_line = int(self.kw['n_spans'])
        self.repeat = bool(repeat)
        self.span = float(self.kw['span'])
        self.behind = int(behind)
        self.ahead = int(ahead)
        self.absorber_spans = int(absorber_spans)
        cw = self.kw['contact_wire']
        c = math.sqrt(cw['tension'] / cw['mass'])
        # Quadratic ramp to alpha_max over the layer: a wave crossing it and back keeps
        # exp(-alpha_max L / (3 c)) of its amplitude. alpha_max = 0.62 c / L keeps 81 %,
        # the end dashpot takes most of the rest: measured against a long fixed line,
        # stronger or shorter layers reflect more from their own gradient at low
        # frequency, where the contact wire on its droppers is a string on an elastic
        # foundation whose impedance the dashpot cannot match (docs/en50318.md, 10).
        La = self.absorber_spans * self.span
        self.absorber_strength = (float(absorber_strength) if absorber_strength is not None
                                  else (0.62 * c / La if La > 0 else 0.0))
        self._eval = self.kw.get('evaluation_spans')
        self.contact_stiffness = float(self.kw.get('contact_stiffness', 50_000.0))
        self.coupling = self.kw.get('coupling', 'force')
        self.element_length = float(self.kw.get('element_length', 0.5))
        self.nominal_height = float(self.kw.get('nominal_height', 5.3))
        self._models: dict[tuple, FemCatenary] = {}
        self.offsets = np.zeros(1)
        self.reset(0.0, 0.0)

    # ------------------------------------------------------------------ window
    def window_spans(self, spread: float = 0.0) -> int:
        """Return the window's spans for contact points ``spread`` metres apart."""
        w = (2 * self.absorber_spans + self.behind + self.ahead + 1
             + int(math.ceil(spread / self.span - 1e-9)))
        return w if self.repeat else min(w, self.n_line)

    def _model(self, W: int, rear_open: bool, front_open: bool) -> FemCatenary:
        key = (W, rear_open, front_open)
        m = self._models.get(key)
        if m is None:
            kw = dict(self.kw)
            kw.update(n_spans=W, evaluation_spans=None, open_ends=(rear_open, front_open),
                      absorber_length=self.absorber_spans * self.span,
                      absorber_strength=self.absorber_strength)
            m = FemCatenary(**kw)
            m.block_limit = 0
            self._models[key] = m
        return m

    def _start_span(self, x_rear: float) -> int:
        k = int(math.floor(x_rear / self.span)) - self.behind - self.absorber_spans
        if self.repeat:
            return max(k, 0)
        return min(max(k, 0), self.n_line - self.W)

    def _ends(self, k0: int) -> tuple[bool, bool]:
        if self.repeat:
            return k0 > 0, True
        return k0 > 0, k0 + self.W < self.n_line

    @property
    def fe(self) -> FemCatenary:
        """The FE model of the window where it sits now."""
        return self.model

    # ------------------------------------------------------------------ interface
    @property
    def length(self) -> float:
        """Length of the line (m); infinite for a repeated section."""
        return math.inf if self.repeat else self.span * self.n_line

    @property
    def period(self) -> float:
        """Length of the repeated section (one span, m)."""
        return self.span

    def geometry(self) -> LineGeometry:
        """Supports and droppers: the whole line, or one section of an endless one."""
        n = 1 if self.repeat else self.n_line
        supports = [i * self.span for i in range(n + 1)]
        droppers = [i * self.span + p for i in range(n)
                    for p in np.asarray(self.kw['droppers']['positions']).tolist()]
        return LineGeometry(supports=supports, droppers=droppers,
                            length=self.span * n, nominal_height=self.nominal_height,
                            period=self.span if self.repeat else None)

    def evaluation_window(self):
        """Track positions [first, last) of the evaluated spans."""
        if self._eval is None:
            return None
        a, b = self._eval
        if self.repeat:  # endless: from the first evaluated span on
            return a * self.span, math.inf
        return a * self.span, b * self.span

    def reset(self, x0, static_force) -> None:
        """Settle statically under the contact forces at ``x0`` (one or several points)."""
        xs = np.atleast_1d(np.asarray(x0, dtype=float))
        fs = np.broadcast_to(np.asarray(static_force, dtype=float), xs.shape)
        self._check_positions(xs)
        self.W = self.window_spans(float(xs.max() - xs.min()))
        self.k0 = self._start_span(float(xs.min()))
        self.model = self._model(self.W, *self._ends(self.k0))
        m = self.model
        m.reset_multi(xs - self.k0 * self.span, fs)
        self.shifts = 0
        self.pos = xs.copy()

    def prepare(self, dt: float) -> None:
        """Build every window the run can need, factorised for ``dt``, now.

        With the contact responses of the spans the contact points cross, so that no
        tick pays for them.
        """
        variants = {(False, True), (True, True)} if self.repeat else {
            self._ends(k) for k in range(0, max(self.n_line - self.W, 0) + 1)}
        for ends in sorted(variants):
            m = self._model(self.W, *ends)
            per = int(m.support_nodes[1] - m.support_nodes[0])   # elements per span
            a = self.absorber_spans
            m.prepare(dt, range(a * per, (self.W - a) * per))

    def reset_multi(self, xs, static_forces) -> None:
        """Settle statically under ``static_forces[i]`` (N) at ``xs[i]`` (m)."""
        self.reset(xs, static_forces)

    def _check_positions(self, xs) -> None:
        if np.any(xs < 0) or (not self.repeat and np.any(xs > self.length + 1e-9)):
            raise ValueError(f'contact point(s) {np.round(xs, 3).tolist()} m outside the line '
                             f'[0, {self.length:g}] m')

    def _move(self, x_rear: float) -> None:
        k_new = self._start_span(x_rear)
        if k_new == self.k0:
            return
        if k_new < self.k0:
            raise ValueError('the window only moves forward along the line')
        m = self.model
        new = self._model(self.W, *self._ends(k_new))
        shift = k_new - self.k0
        nd = m.ndof
        d = shift * self._dofs_per_span(m)
        dd = shift * m.dropper_pos.size
        u, v, a = m.u, m.v, m.a
        s, sd, slack = m._s, m._sd, m.slack
        new.adopt(m)
        for src, name in ((u, 'u'), (v, 'v'), (a, 'a')):
            out = np.zeros(nd)
            if d < nd:
                out[:nd - d] = src[d:]
            out[new.fixed] = 0.0
            setattr(new, name, out)
        new._s = np.concatenate([s[dd:], np.zeros(min(dd, s.size))])[:s.size]
        new._sd = np.concatenate([sd[dd:], np.zeros(min(dd, sd.size))])[:sd.size]
        # The dropper stretch of the entering span is that of its static shape (zero).
        new._s_next = None
        new.slack = slack[slack >= dd] - dd
        new.pos = m.pos - shift * self.span
        new.positions = m.positions - shift * self.span
        self.model = new
        self.k0 = k_new
        self.shifts += shift

    @staticmethod
    def _dofs_per_span(m: FemCatenary) -> int:
        return 4 * int(m.support_nodes[1] - m.support_nodes[0])

    def wire(self) -> tuple[float, float]:
        """Wire height (m) and rate along the path (m/s) at the (first) contact point."""
        return self.model.wire()

    def wires(self) -> list[tuple[float, float]]:
        """Wire height and rate at every contact point, in the order of ``reset``."""
        return self.model.wires()

    def step(self, dt: float, x_next: float, force: float) -> None:
        """Advance by ``dt`` with the contact point moving to ``x_next`` under ``force``."""
        self.step_multi(dt, [x_next], [force])

    def step_multi(self, dt: float, xs, forces) -> None:
        """Advance by ``dt``, contact points moving to ``xs`` under ``forces`` (N)."""
        xs = np.asarray(xs, dtype=float)
        self._check_positions(xs)
        self._move(float(xs.min()))
        off = self.k0 * self.span
        if xs.size == 1:
            self.model.step(dt, float(xs[0]) - off, float(forces[0]))
        else:
            self.model.step_multi(dt, xs - off, forces)
        self.pos = xs

    def coupled_step(self, dt: float, x_next: float, panto) -> float:
        """Monolithic step with a linear pantograph (see FemCatenary.coupled_step)."""
        self._move(float(x_next))
        return self.model.coupled_step(dt, float(x_next) - self.k0 * self.span, panto)

    def support_uplift_at(self, xs: np.ndarray) -> np.ndarray:
        """Contact-wire displacement from the static shape at supports ``xs`` (m, absolute).

        Supports outside the window (far from every contact point) read 0.
        """
        m = self.model
        k = np.rint(np.asarray(xs) / self.span).astype(int) - self.k0
        out = np.zeros(k.size)
        ok = (k >= 0) & (k < m.support_nodes.size)
        out[ok] = m.u[4 * m.support_nodes[k[ok]]]
        return out

    @property
    def last_force(self) -> float:
        """Contact force of the last step (N)."""
        return self.model.last_force
