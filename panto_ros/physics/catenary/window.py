"""Finite-element catenary of any length: a window of spans that moves with the pantographs.

The line is a section of identical spans (or a sequence of sections, ``line.sections``),
as configured (finite, anchored at both ends) or repeated without end (``line.repeat``).
Only a window of spans around the contact points is modelled, with
:class:`.fem.FemCatenary` on the window's mesh; an end that is not the line's anchor is
open (end springs, wave-impedance dashpots and a damping layer over ``absorber_spans`` +
``tail_spans`` spans, the tail meshed coarsely), so the waves leave with small
reflection. The window jumps by whole spans, a relabelling of the degrees of freedom,
so meshes and factors never change. docs/en50318.md, section 10, gives why and how far.

A geometry deviation (:mod:`.deviation`) is a function of the track: each window's
model takes the deviation of the track spans it holds. Heights and dropper-length
errors change the static shape only, so such a window is a copy of the ideal window of
its spans' layout sharing its mesh and factors (:meth:`.fem.FemCatenary.as_built`);
dropper-position errors move the mesh's nodes, so each window is meshed and factorised
anew at the shift into it. docs/lines.md gives the cost.
"""

from __future__ import annotations

import bisect
from collections import OrderedDict
import math

import numpy as np
import scipy.sparse

from panto_ros.physics.catenary.base import Catenary, LineGeometry
from panto_ros.physics.catenary.fem import FemCatenary
from panto_ros.physics.catenary.fem_assembly import section_layout
from panto_ros.physics.params import ConfigError, ParamReader

#: Windows whose factors and contact responses stay in memory (the most recently used).
FACTORS_KEPT = 4
#: Windows of a line with a geometry deviation kept built (the most recently used): each
#: start span is a window of its own, so they are not kept all.
BUILT_KEPT = 4


class SpanLayout:
    """The spans of a line, one section or several (``line.sections``), along the track.

    ``unit`` is the line's spans, (length, dropper positions) each: the sequence that
    repeats (``repeat``), or the whole finite line; a line of one section repeats one
    span. ``unit_kind`` numbers the distinct spans, so that windows over the same run
    of spans share what is built for them (the FE window's mesh and factors, the
    modal window's modes). Used by :class:`MovingWindowFem` and the modal window
    (:mod:`.realtime`); the host class sets ``repeat`` first.
    """

    def _layout(self, kw: dict, sections: list[tuple[str, dict]] | None) -> None:
        """Lay out the spans of FemCatenary keywords ``kw`` or of ``sections``."""
        self.sections = None
        if sections:
            unit, self.sections = section_layout(sections)
        else:
            pos = np.asarray(kw['droppers']['positions'], dtype=float)
            unit = [(float(kw['span']), pos)] * (1 if self.repeat else int(kw['n_spans']))
        kinds: dict[tuple, int] = {}
        self.unit = unit
        self.unit_kind = [kinds.setdefault((float(L), tuple(p.tolist())), len(kinds))
                          for L, p in unit]
        self.unit_starts = np.concatenate([[0.0], np.cumsum([L for L, _ in unit])])
        self.unit_drops = np.concatenate([[0], np.cumsum([len(p) for _, p in unit])])
        self.unit_list = self.unit_starts.tolist()
        self.n_unit = len(unit)
        self.unit_length = float(self.unit_starts[-1])
        self.n_line = self.n_unit if not self.repeat else int(kw['n_spans'])
        self.min_span = float(min(L for L, _ in unit))

    def span_index(self, x: float) -> int:
        """Return the index of the span at track position ``x`` (from 0 at the start)."""
        if self.repeat:
            q = math.floor(x / self.unit_length)
            r = x - q * self.unit_length
        else:
            q, r = 0, x
        i = min(max(bisect.bisect_right(self.unit_list, r) - 1, 0), self.n_unit - 1)
        return q * self.n_unit + i

    def span_start(self, j: int) -> float:
        """Return the track position (m) of span ``j``'s first support."""
        q, i = divmod(int(j), self.n_unit) if self.repeat else (0, int(j))
        return q * self.unit_length + float(self.unit_starts[i])

    def dropper_index(self, j: int) -> int:
        """Return the track index (from 0 at the start) of span ``j``'s first dropper."""
        q, i = divmod(int(j), self.n_unit) if self.repeat else (0, int(j))
        return q * int(self.unit_drops[-1]) + int(self.unit_drops[i])

    def _spec(self, j: int) -> int:
        return j % self.n_unit if self.repeat else j

    def window_layout(self, k0: int, W: int) -> tuple[tuple, list]:
        """Return the kinds of spans ``k0``..``k0 + W - 1`` (a key) and their layout."""
        specs = [self._spec(j) for j in range(k0, k0 + W)]
        return tuple(self.unit_kind[i] for i in specs), [self.unit[i] for i in specs]

    def sections_geometry(self, nominal_height: float) -> LineGeometry:
        """Supports, droppers and sections of a line of sections (one period if endless)."""
        drp = [x0 + p for x0, (_, pos) in zip(self.unit_list, self.unit)
               for p in pos.tolist()]
        return LineGeometry(supports=list(self.unit_list), droppers=drp,
                            length=self.unit_length, nominal_height=nominal_height,
                            period=self.unit_length if self.repeat else None,
                            sections=[dict(s) for s in self.sections])


def carry_matrix(old: FemCatenary, new: FemCatenary, shift: int) -> scipy.sparse.csr_matrix:
    """Return the matrix that carries a nodal vector of ``old`` over a shift to ``new``.

    Span i of ``new`` is span i + shift of ``old``: copied node for node where both
    mesh it alike, interpolated where one of them is a coarse tail span (the cubic
    Hermite functions of the old span's elements, beam.shape, for both wires: a coarse
    field carried to a fine span is the coarse elements' own field); the spans entering
    ahead start at zero. Each node of ``new`` is set once (a support shared by two
    spans by the first of them).
    """
    rows, cols, vals = [], [], []
    so, sn = old.support_nodes, new.support_nodes
    for i in range(new.n_spans):
        j = i + shift
        if j >= old.n_spans:
            break
        a0, a1 = int(so[j]), int(so[j + 1]) + 1
        b0, b1 = int(sn[i]), int(sn[i + 1]) + 1
        first = 0 if i == 0 else 1
        if a1 - a0 == b1 - b0:
            r = np.arange(4 * (b0 + first), 4 * b1)
            rows.append(r)
            cols.append(r - 4 * b0 + 4 * a0)
            vals.append(np.ones(r.size))
            continue
        xo = old.x[a0:a1] - old.x[a0]
        xq = (new.x[b0:b1] - new.x[b0])[first:]
        nodes = np.arange(b0 + first, b1)
        e = np.clip(np.searchsorted(xo, xq, side='right') - 1, 0, xo.size - 2)
        h = xo[e + 1] - xo[e]
        xi = (xq - xo[e]) / h
        xi2, xi3 = xi * xi, xi * xi * xi
        shape = (1 - 3 * xi2 + 2 * xi3, h * (xi - 2 * xi2 + xi3), 3 * xi2 - 2 * xi3,
                 h * (xi3 - xi2))
        slope = ((-6 * xi + 6 * xi2) / h, 1 - 4 * xi + 3 * xi2, (6 * xi - 6 * xi2) / h,
                 3 * xi2 - 2 * xi)
        src = 4 * (a0 + e)
        for off in (0, 2):
            for k, dof in enumerate((src + off, src + off + 1, src + 4 + off, src + 5 + off)):
                for row, w in ((4 * nodes + off, shape[k]), (4 * nodes + off + 1, slope[k])):
                    rows.append(row)
                    cols.append(dof)
                    vals.append(w)
    P = scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                         np.concatenate(cols))),
                                shape=(new.ndof, old.ndof))
    P.eliminate_zeros()
    return P


def _check_window(behind, ahead, absorber_spans, tail_spans, tail_element,
                  where: str) -> tuple[int, int]:
    """Raise on a bad ``window:`` value; return the tail spans (rear, front)."""
    if behind < 1 or ahead < 1:
        raise ConfigError(f'{where}: window.behind and window.ahead must be >= 1, got '
                          f'{behind} and {ahead}')
    if absorber_spans < 0:
        raise ConfigError(f'{where}: window.absorber_spans must be >= 0, '
                          f'got {absorber_spans}')
    tails = tuple(int(t) for t in np.broadcast_to(np.asarray(tail_spans, dtype=int), 2))
    if min(tails) < 0:
        raise ConfigError(f'{where}: window.tail_spans must be >= 0, got {tail_spans}')
    if not tail_element > 0:
        raise ConfigError(f'{where}: window.tail_element must be > 0 m, '
                          f'got {tail_element}')
    return tails


class MovingWindowFem(SpanLayout, Catenary):
    """The FE line of :mod:`.fem` on a window of spans that follows the contact points.

    ``line_kwargs`` are FemCatenary's keywords (one span section, ``n_spans`` spans);
    ``repeat`` makes the line endless. The window holds ``behind`` spans behind the
    rearmost contact point's span, ``ahead`` spans ahead of the leading one's, and at
    each end ``absorber_spans`` damping-layer spans on the line's mesh and
    ``tail_spans`` (one count, or (rear, front)) coarse ones with elements of at most
    ``tail_element`` metres, all in the layer, at both ends; an end at a real anchor has
    no layer and is meshed finely throughout. ``absorber_strength`` overrides the
    layer's alpha_max (1/s). ``sections``, (name, FemCatenary keywords) in track order,
    makes the line that sequence of sections. ``deviation``
    (:class:`.deviation.Deviation`) builds the line as built: each window takes the
    deviation of the track spans it holds.
    """

    multi_contact = True

    def __init__(self, line_kwargs: dict, *, behind: int = 2, ahead: int = 3,
                 absorber_spans: int = 4, absorber_strength: float | None = None,
                 tail_spans: int | tuple[int, int] = 6, tail_element: float = 2.2,
                 repeat: bool = False, name: str = '', where: str = 'fem',
                 sections: list[tuple[str, dict]] | None = None, deviation=None):
        tails = _check_window(behind, ahead, absorber_spans, tail_spans, tail_element, where)
        self.name = name
        self.where = where
        self.kw = dict(line_kwargs)
        self.kw['name'] = name
        self.kw['where'] = where
        self.repeat = bool(repeat)
        self.span = float(self.kw['span'])
        self._layout(self.kw, sections)
        self.behind = int(behind)
        self.ahead = int(ahead)
        self.absorber_spans = int(absorber_spans)
        #: Coarse tail spans at the rear and front open ends.
        self.tail_spans = tails
        self.tail_element = float(tail_element)
        #: Spans of each open end's damping layer (fine absorber spans and coarse tail).
        self.layer_spans = tuple(self.absorber_spans + t for t in tails)
        self._set_layer_strength(absorber_strength)
        self._eval = self.kw.get('evaluation_spans')
        self.contact_stiffness = float(self.kw.get('contact_stiffness', 50_000.0))
        self.coupling = self.kw.get('coupling', 'force')
        self.element_length = float(self.kw.get('element_length', 0.5))
        self.nominal_height = float(self.kw.get('nominal_height', 5.3))
        self._models: dict[tuple, FemCatenary] = {}
        self._hot: OrderedDict[tuple, FemCatenary] = OrderedDict()
        self._carry: OrderedDict[tuple, scipy.sparse.csr_matrix] = OrderedDict()
        #: The line as built (:class:`.deviation.Deviation`), or None: the design.
        self.deviation = deviation
        self._built: OrderedDict[tuple, FemCatenary] = OrderedDict()
        if deviation is not None:
            self._check_deviation(deviation)
        if self.sections:
            self._eval_x = None
            if self._eval is not None:
                self._eval_x = (self.span_start(self._eval[0]), self.span_start(self._eval[1]))
        self.offsets = np.zeros(1)
        self.reset(0.0, 0.0)

    @classmethod
    def from_params(cls, p: ParamReader, name: str = '',
                    deviation=None) -> 'MovingWindowFem':
        """Build from an FE line's ``parameters`` (:meth:`.fem.FemCatenary.read_line`)."""
        kw, section_kw, window, repeat = FemCatenary.read_line(p, name)
        window.pop('moving', None)
        return cls(kw, repeat=repeat, name=name, where=kw['where'], sections=section_kw,
                   deviation=deviation, **window)

    def _check_deviation(self, dev) -> None:
        """Raise if ``dev`` does not cover the line: measured heights past their end."""
        lo, hi = dev.extent()
        if self.repeat and math.isfinite(hi):
            raise ConfigError(
                f'{self.where}: the measured heights of the geometry deviation ({dev.where}) '
                f'cover {lo:g}-{hi:g} m and the endless line (line.repeat) runs on past '
                f'{hi:g} m, where it has no height to take: use a finite line as long as '
                'the survey (window.moving, not line.repeat), or a PSD (vertical.psd)')
        if not self.repeat:   # the table names any support it does not cover
            dev.heights(np.array([self.span_start(j) for j in range(self.n_line + 1)]))

    def _on_track(self, k0: int):
        """Return the deviation as the window that starts at span ``k0`` sees it."""
        return self.deviation.on_track(self.span_start(k0), self.dropper_index(k0))

    @property
    def _moved_droppers(self) -> bool:
        """Whether the deviation moves droppers: every window then has its own mesh."""
        return self.deviation is not None and bool(self.deviation.position_error)

    def _set_layer_strength(self, absorber_strength: float | None) -> None:
        """Set the front layer's alpha_max: ``absorber_strength``, or the default."""
        cw = self.kw['contact_wire']
        c = math.sqrt(cw['tension'] / cw['mass'])
        # Quadratic ramp to alpha_max over the layer: a wave crossing it and back keeps
        # exp(-alpha_max L / (3 c)) of its amplitude (in the line's frame). Without a
        # tail alpha_max = 0.62 c / L (81 % back, the dashpot takes the rest); with one,
        # the layer keeps that 4-span layer's largest gradient and absorbs more (27 %
        # back over 10 spans), since the dashpot reflects the 1-8.5 Hz band
        # (docs/en50318.md, 10).
        self._c = c
        self._strength = None if absorber_strength is None else float(absorber_strength)
        La = self.layer_spans[1] * self.span
        #: The front layer's alpha_max (1/s).
        self.absorber_strength = (self._strength if self._strength is not None
                                  else (self._default_strength(La, self.tail_spans[1])
                                        if La > 0 else 0.0))

    def _default_strength(self, La: float, tail: int) -> float:
        """Layer strength alpha_max (1/s) of a layer ``La`` metres long."""
        if tail == 0:
            return 0.62 * self._c / La
        # Longer layers keep the largest gradient of the 4-span layer (2 alpha_max / La
        # at its deep end, what sets its own reflection) and so absorb more.
        L4 = 4 * self.span
        return 0.62 * self._c * La / L4 ** 2

    # ------------------------------------------------------------------ window
    def window_spans(self, spread: float = 0.0) -> int:
        """Return the window's spans for contact points ``spread`` metres apart."""
        w = (sum(self.layer_spans) + self.behind + self.ahead + 1
             + int(math.ceil(spread / self.min_span - 1e-9)))
        return w if self.repeat else min(w, self.n_line)

    def _model_at(self, k0: int) -> FemCatenary:
        """Return the window's FE model when its first span is span ``k0`` of the line."""
        return self._model(self.W, *self._ends(k0), k0=k0)

    def _key(self, W: int, rear_open: bool, front_open: bool, k0: int = 0) -> tuple:
        """Return what makes a window's mesh, K and M: its spans' layout (and start)."""
        key = (W, rear_open, front_open, self.window_layout(k0, W)[0])
        return key + (k0,) if self._moved_droppers else key

    def _model(self, W: int, rear_open: bool, front_open: bool, k0: int = 0) -> FemCatenary:
        """Return the window's model: built once per key, or per start with a deviation.

        The model that owns the factors (``_hot``, the last ``FACTORS_KEPT``) is the
        ideal window of the key; with a deviation of heights and dropper lengths only,
        the window's model is its copy as built (:meth:`.fem.FemCatenary.as_built`);
        with dropper-position errors, the window's own.
        """
        key = self._key(W, rear_open, front_open, k0)
        store = self._built if self._moved_droppers else self._models
        owner = store.get(key)
        if owner is None:
            owner = self._build(W, rear_open, front_open, k0,
                                self._on_track(k0) if self._moved_droppers else None)
            owner.mesh_key = key
            store[key] = owner
        m = owner
        if self.deviation is not None:
            if not self._moved_droppers:
                m = self._built.get((key, k0))
                if m is None:
                    m = self._built[key, k0] = owner.as_built(self._on_track(k0), self.where)
            self._built.move_to_end(key if self._moved_droppers else (key, k0))
            while len(self._built) > BUILT_KEPT:
                self._built.popitem(last=False)
        self._hot[key] = owner
        self._hot.move_to_end(key)
        while len(self._hot) > FACTORS_KEPT:
            _, old = self._hot.popitem(last=False)
            old._factors.clear()
        return m

    def _build(self, W: int, rear_open: bool, front_open: bool, k0: int,
               deviation) -> FemCatenary:
        """Build the FE model of the window of ``W`` spans from span ``k0``."""
        kw = dict(self.kw)
        layout = self.window_layout(k0, W)[1]
        lengths = [L for L, _ in layout]
        ar, af = self.layer_spans
        La = (sum(lengths[:ar]), sum(lengths[W - af:]) if af else 0.0)
        t = self.tail_spans
        strength = tuple(self._strength if self._strength is not None else
                         (self._default_strength(v, tt) if v > 0 else 0.0)
                         for v, tt in zip(La, t))
        kw.update(n_spans=W, evaluation_spans=None, open_ends=(rear_open, front_open),
                  absorber_length=La, absorber_strength=strength,
                  coarse_spans=(t[0] if rear_open else 0, t[1] if front_open else 0),
                  coarse_element=self.tail_element,
                  layout=layout, deviation=deviation)
        m = FemCatenary(**kw)
        m.block_limit = 0
        return m

    @property
    def refactors_at_shifts(self) -> bool:
        """Whether the line has more distinct windows than ``FACTORS_KEPT``.

        Then a run along it factorises a window again at some shifts (batch and
        lockstep runs only take longer; a realtime tick there overruns). With a
        geometry deviation every shift builds its window (its static shape, or with
        dropper-position errors its mesh and factors): True.
        """
        if self.deviation is not None:
            return True
        starts = range(0, self.n_unit + 1) if self.repeat else range(
            0, max(self.n_line - self.W, 0) + 1)
        return len({self._key(self.W, *self._ends(k), k0=k) for k in starts}) > FACTORS_KEPT

    def _start_span(self, x_rear: float) -> int:
        k = self.span_index(x_rear) - self.behind - self.layer_spans[0]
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
        return math.inf if self.repeat else self.unit_length

    @property
    def period(self) -> float:
        """Length of the repeated part (one span, or the sequence of sections, m)."""
        return self.unit_length if self.sections else self.span

    def geometry(self) -> LineGeometry:
        """Supports and droppers: the whole line, or one section of an endless one."""
        if self.sections:
            return self.sections_geometry(self.nominal_height)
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
        if self.sections:
            return (self._eval_x[0], math.inf) if self.repeat else self._eval_x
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
        self.offset = self.span_start(self.k0)
        self.model = self._model_at(self.k0)
        m = self.model
        m.reset_multi(xs - self.offset, fs)
        self.shifts = 0
        self.pos = xs.copy()

    def prepare(self, dt: float) -> None:
        """Build the windows the run needs next, factorised for ``dt``, now.

        With the contact responses of the spans the contact points cross, so that no
        tick pays for them: every window of a line of one section (two at most), the
        next ``FACTORS_KEPT`` distinct ones of a line of sections.
        """
        last = self.k0 + self.n_unit if self.repeat else max(self.n_line - self.W, 0)
        done = set()
        for k in range(self.k0, last + 1):
            key = self._key(self.W, *self._ends(k), k0=k)
            if key in done:
                continue
            if len(done) == FACTORS_KEPT:
                break
            done.add(key)
            m = self._model_at(k)
            # The contact points cross every span but an open end's layer (at an anchored
            # end, the spans up to the anchor).
            ar, af = self.layer_spans
            sn = m.support_nodes
            lo = int(sn[min(ar, self.W)]) if m.open_ends[0] else 0
            hi = int(sn[max(self.W - af, 0)]) if m.open_ends[1] else int(sn[-1])
            m.prepare(dt, range(lo, hi))
        # The carry matrices of the shifts between those windows (a coarse tail).
        if any(self.tail_spans):
            stop = last + 1 if self.repeat else last    # the shifts k -> k + 1 ahead
            store = self._built if self._moved_droppers else self._models
            for k in range(self.k0, min(stop, self.k0 + FACTORS_KEPT * self.n_unit)):
                a = self._key(self.W, *self._ends(k), k0=k)
                b = self._key(self.W, *self._ends(k + 1), k0=k + 1)
                m, n = store.get(a), store.get(b)
                if m is not None and n is not None and (a, b, 1) not in self._carry:
                    self._carry[a, b, 1] = carry_matrix(m, n, 1)
        self._model_at(self.k0)   # the window in use is the most recent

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
        new = self._model_at(k_new)
        shift = k_new - self.k0
        offset = self.span_start(k_new)
        # The spans dropped behind: their dofs (4 per node, up to the kept first
        # support) and droppers; what follows is the kept spans', in the same order.
        if shift < self.W:
            d = 4 * int(m.support_nodes[shift])
            dd = int(np.searchsorted(m.dropper_x, m.support_x[shift]))
        else:
            d, dd = m.ndof, m.n_droppers
        u, v, a = m.u, m.v, m.a
        s, sd, slack = m._s, m._sd, m.slack
        new.adopt(m)
        self._carry_motion(m, new, shift, d, (u, v, a))
        # The dropper stretch of the entering span is that of its static shape (zero).
        kd = min(m.n_droppers - dd, new.n_droppers)
        for src, name in ((s, '_s'), (sd, '_sd')):
            out = np.zeros(new.n_droppers)
            out[:kd] = src[dd:dd + kd]
            setattr(new, name, out)
        new._s_next = None
        new.slack = slack[slack >= dd] - dd
        new.pos = m.pos - (offset - self.offset)
        new.positions = m.positions - (offset - self.offset)
        self.model = new
        self.k0 = k_new
        self.offset = offset
        self.shifts += shift

    def _carry_motion(self, m: FemCatenary, new: FemCatenary, shift: int, d: int,
                      motion) -> None:
        """Give ``new`` the kept spans' (u, v, a) of ``m``, from its dof ``d`` on.

        The spans entering ahead start at rest in their static shape (zero).
        """
        nd = new.ndof
        u, v, a = motion
        if m.coarse_spans == (0, 0) and new.coarse_spans == (0, 0):
            keep = min(m.ndof - d, nd)
            for src, name in ((u, 'u'), (v, 'v'), (a, 'a')):
                out = np.zeros(nd)
                out[:keep] = src[d:d + keep]
                out[new.fixed] = 0.0
                setattr(new, name, out)
            return
        # A coarse tail moves with the window: the spans crossing between it and the
        # fine mesh are interpolated (the matrix is built once per pair of meshes; with
        # dropper-position errors each window has its own, and the last few are kept).
        key = (m.mesh_key, new.mesh_key, shift)
        P = self._carry.get(key)
        if P is None:
            P = self._carry[key] = carry_matrix(m, new, shift)
            if self._moved_droppers:
                while len(self._carry) > 2 * BUILT_KEPT:
                    self._carry.popitem(last=False)
        for src, name in ((u, 'u'), (v, 'v'), (a, 'a')):
            out = P @ src
            out[new.fixed] = 0.0
            setattr(new, name, out)

    def wire(self) -> tuple[float, float]:
        """Wire height (m) and rate along the path (m/s) at the (first) contact point."""
        return self.model.wire()

    def wires(self) -> list[tuple[float, float]]:
        """Wire height and rate at every contact point, in the order of ``reset``."""
        return self.model.wires()

    def step(self, dt: float, x_next: float, force: float) -> None:
        """Advance by ``dt`` with the contact point moving to ``x_next`` under ``force``."""
        self.step_multi(dt, [x_next], [force])

    def predict_ahead(self, dt: float, xs) -> bool:
        """Solve the window's next predictor now, unless the window moves at that step.

        A moving window carries its state into the next window's model first, so the
        predictor of a shift's step is solved in the step, after the shift.
        """
        xs = np.asarray(xs, dtype=float)
        if self._start_span(float(xs.min())) != self.k0:
            return False
        return self.model.predict_ahead(dt)

    def step_multi(self, dt: float, xs, forces) -> None:
        """Advance by ``dt``, contact points moving to ``xs`` under ``forces`` (N)."""
        xs = np.asarray(xs, dtype=float)
        self._check_positions(xs)
        self._move(float(xs.min()))
        off = self.offset
        if xs.size == 1:
            self.model.step(dt, float(xs[0]) - off, float(forces[0]))
        else:
            self.model.step_multi(dt, xs - off, forces)
        self.pos = xs

    def coupled_step(self, dt: float, x_next: float, panto) -> float:
        """Monolithic step with a linear pantograph (see FemCatenary.coupled_step)."""
        self._move(float(x_next))
        return self.model.coupled_step(dt, float(x_next) - self.offset, panto)

    def support_uplift_at(self, xs: np.ndarray) -> np.ndarray:
        """Contact-wire displacement from the static shape at supports ``xs`` (m, absolute).

        Supports outside the window (far from every contact point) read 0.
        """
        m = self.model
        xs = np.atleast_1d(np.asarray(xs, dtype=float))
        if self.sections:
            j = np.array([self.span_index(x + 0.5 * self.min_span) for x in xs.tolist()])
            k = j - self.k0
        else:
            k = np.rint(xs / self.span).astype(int) - self.k0
        out = np.zeros(k.size)
        ok = (k >= 0) & (k < m.support_nodes.size)
        out[ok] = m.u[4 * m.support_nodes[k[ok]]]
        return out

    def supports_from(self, x0: float, x1: float) -> np.ndarray:
        """Return the supports (m) from the one at or before ``x0`` to two past ``x1``."""
        if not self.sections:
            L = self.span
            return L * np.arange(math.floor(x0 / L), math.ceil(x1 / L) + 2)
        j0, j1 = self.span_index(x0), self.span_index(x1)
        return np.array([self.span_start(j) for j in range(j0, j1 + 3)])

    @property
    def last_force(self) -> float:
        """Contact force of the last step (N)."""
        return self.model.last_force
