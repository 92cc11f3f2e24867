"""Tension sections joined by overlap spans: two contact wires under the panhead.

A real line is a chain of tension sections, each anchored at both ends. Two sections
overlap over ``spans`` spans (typically 1-3) in which both run side by side on the
same masts: the outgoing section's wires rise out of running toward its anchor, the
incoming section's come down from theirs into running. The plane model here:

- each section is a whole :class:`.fem.FemCatenary` (its own wires, tensions, droppers,
  anchored at both ends) whose design heights at the supports of an overlap are raised
  by the stated amounts (``heights.outgoing`` / ``heights.incoming``, m above the
  nominal contact-wire height at the overlap's supports), linear between supports; the
  messenger is raised with it (its supports at the system height above the raised
  contact wire), so the droppers keep their length: an assumption, stated in the
  shipped config. The sections share nothing but the masts' positions (the steady arms
  and messenger supports are springs to ground), so in this model they are coupled
  only through the panhead;
- the panhead is in unilateral penalty contact with each wire (the line's contact
  stiffness per wire), one force per wire; the contact force is their sum. Wires are
  numbered by slot: the chain's sections alternate between slot 0 and slot 1, so at
  most two wires are under the panhead at any point;
- a section is modelled from the moment the panhead reaches its first support (until
  then it is at rest in its static shape, exactly: it has never been loaded) until the
  panhead has passed its last support (it can no longer act on the panhead), so a line
  repeated without end (``line.repeat``) is a chain of anchored sections of which at
  most two are stepped at a time; instances of the same section alternate between two
  models so their meshes and factors are built once.

The partitioned coupling (``step_wires``, :func:`panto_ros.physics.simulation.simulate`)
and the monolithic one with a linear pantograph (``coupled_step``,
:func:`panto_ros.physics.simulation.simulate_monolithic`) take two wires; a single total
force (``step``), several pantographs and the moving window refuse a line with overlaps.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.catenary.base import Catenary, LineGeometry, read_sections
from panto_ros.physics.catenary.fem import FemCatenary
from panto_ros.physics.params import ConfigError, ParamReader


def split_force(force: float, wires, stiffness: float, dt: float) -> list[float]:
    """Return each wire's share of a total penalty force (N), per wire slot.

    The pantograph that sent ``force`` was in penalty contact (``stiffness`` N/m, no
    contact damping) with each wire of ``wires`` ((z, v) per slot, or None), extrapolated
    over the tick to w_i = z + v dt: force = sum_i k max(0, z_h - w_i) for the one head
    height z_h that gives it, so each wire's share k max(0, z_h - w_i) follows from the
    sum alone (what a node that receives the total force uses).
    """
    out = [0.0] * len(wires)
    if not force > 0.0:
        return out
    w = sorted((z + v * dt, i) for i, (z, v) in
               ((i, s) for i, s in enumerate(wires) if s is not None))
    if not w:
        return out
    k = float(stiffness)
    acc = 0.0
    zh = w[0][0] + force / k
    for m, (wm, _) in enumerate(w, start=1):
        acc += wm
        zh = (force / k + acc) / m
        if m == len(w) or zh <= w[m][0]:
            break
    for wi, i in w:
        out[i] = k * max(0.0, zh - wi)
    return out


class SectionFem(FemCatenary):
    """One anchored tension section whose wires rise at its ends (overlap spans).

    ``rise_start`` (``rise_end``) is the contact wire's design height (m, above the
    nominal height) at the first (last) supports of the section, from its end; the
    other supports are at the nominal height and the height is linear between supports
    (plus the line's presag). The messenger's supports rise with the contact wire.
    """

    def __init__(self, *, rise_start=(), rise_end=(), **kw):
        self._rise_start = np.asarray(rise_start, dtype=float)
        self._rise_end = np.asarray(rise_end, dtype=float)
        n = len(kw.get('layout') or ()) or int(kw['n_spans'])
        if self._rise_start.size + self._rise_end.size > n + 1:
            raise ConfigError(f"{kw.get('where', 'fem')}: the section's {n} spans cannot "
                              f'hold both overlaps ({self._rise_start.size} and '
                              f'{self._rise_end.size} supports)')
        super().__init__(**kw)

    def support_rise(self) -> np.ndarray:
        """Contact-wire design height at every support from the overlaps (m)."""
        r = np.zeros(self.support_x.size)
        if self._rise_start.size:
            r[:self._rise_start.size] = self._rise_start
        if self._rise_end.size:
            r[r.size - self._rise_end.size:] = self._rise_end
        return r

    def design_height(self, x: np.ndarray) -> np.ndarray:
        """Contact-wire design height (m): the line's, raised over the overlaps."""
        base = super().design_height(x)
        return base + np.interp(np.asarray(x, dtype=float), self.support_x,
                                self.support_rise())

    def messenger_support_heights(self) -> np.ndarray:
        """Messenger heights at the supports: raised with the contact wire."""
        return super().messenger_support_heights() + self.support_rise()


class OverlapLine(Catenary):
    """A chain of anchored FE tension sections joined by overlaps of ``spans`` spans.

    ``sections``: (name, FemCatenary keywords) in track order, each with its own wires,
    tensions and spans. ``outgoing`` / ``incoming``: the contact wire's rise (m) at the
    ``spans + 1`` supports of each overlap, in track order, of the section leaving and
    the one entering service. ``repeat``: the chain repeats without end (the last
    section overlaps the first of the next period). ``evaluation_spans``: [first, last)
    spans counted along the track (the union of the sections' supports).
    """

    multi_contact = False
    #: Contact wires that can be under the panhead at once.
    wire_slots = 2

    def __init__(self, sections: list[tuple[str, dict]], *, spans: int, outgoing,
                 incoming, repeat: bool = False, name: str = '', where: str = 'fem',
                 evaluation_spans: tuple[int, int] | None = None,
                 nominal_height: float = 5.3):
        if not sections:
            raise ConfigError(f'{where}: the line needs at least one section')
        self.name = name
        self.where = where
        self.repeat = bool(repeat)
        self.ov = int(spans)
        self.outgoing = np.asarray(outgoing, dtype=float)
        self.incoming = np.asarray(incoming, dtype=float)
        self.kinds = [(n, dict(kw, name=name, where=kw.get('where', where)))
                      for n, kw in sections]
        self.n = len(self.kinds)
        self.nominal_height = float(nominal_height)
        joined = self.repeat or self.n > 1
        if joined and self.ov < 1:
            raise ConfigError(f'{where}: tension sections follow each other through an '
                              'overlap: line.overlap.spans must be >= 1')
        if joined:
            for arr, key in ((self.outgoing, 'outgoing'), (self.incoming, 'incoming')):
                if arr.size != self.ov + 1:
                    raise ConfigError(f'{where}: line.overlap.heights.{key} must give '
                                      f"{self.ov + 1} heights (the overlap's supports), "
                                      f'got {arr.size}')
        self.lengths = [float(kw['span']) for _, kw in self.kinds]
        self.counts = [int(kw['n_spans']) for _, kw in self.kinds]
        for j in range(self.n if self.repeat else self.n - 1):
            nxt = (j + 1) % self.n
            if abs(self.lengths[j] - self.lengths[nxt]) > 1e-9:
                raise ConfigError(
                    f'{where}: sections {self.kinds[j][0]!r} and {self.kinds[nxt][0]!r} '
                    f'overlap over shared spans, so their span lengths must agree '
                    f'({self.lengths[j]:g} m against {self.lengths[nxt]:g} m)')
        for j, (sec_name, _) in enumerate(self.kinds):
            inner = (j > 0 or self.repeat) and (j < self.n - 1 or self.repeat)
            need = 2 * self.ov + 1 if inner else self.ov + 1
            if joined and self.counts[j] < need:
                raise ConfigError(
                    f'{where}: section {sec_name!r} has {self.counts[j]} spans; between '
                    f'overlaps of {self.ov} spans it needs at least {need} (so that no '
                    'point is under three contact wires)')
        # Track start of each section of the first period; the period.
        adv = [(c - (self.ov if joined else 0)) * L for c, L in zip(self.counts, self.lengths)]
        self.starts0 = np.concatenate([[0.0], np.cumsum(adv)])[:-1]
        self.period = float(sum(adv))
        self._eval = evaluation_spans
        self._models: dict[tuple, SectionFem] = {}
        self.active: dict[int, SectionFem] = {}
        self._t_supports = self._track_supports()
        if evaluation_spans is not None:
            a, b = evaluation_spans
            if not self.repeat and b > self._t_supports.size - 1:
                raise ConfigError(f'{where}: evaluation_spans {list(evaluation_spans)} '
                                  f"past the line's {self._t_supports.size - 1} spans")
        self.contact_stiffness = float(self.kinds[0][1].get('contact_stiffness', 50_000.0))
        self.pos = 0.0
        self.last_force = 0.0
        self._states: list = [None] * self.wire_slots
        self._forces = [0.0] * self.wire_slots

    # ------------------------------------------------------------------ chain
    def _kind(self, k: int) -> int:
        return k % self.n if self.repeat else k

    def start_of(self, k: int) -> float:
        """Track position (m) of section instance ``k``'s first support (its anchor)."""
        q, r = divmod(k, self.n) if self.repeat else (0, k)
        return q * self.period + float(self.starts0[r])

    def end_of(self, k: int) -> float:
        """Track position (m) of section instance ``k``'s last support."""
        j = self._kind(k)
        return self.start_of(k) + self.counts[j] * self.lengths[j]

    def covering(self, x: float) -> list[int]:
        """Section instances whose wires are over track position ``x``, in track order."""
        if self.repeat:
            q = math.floor(x / self.period)
            ks = range(q * self.n - 2, (q + 1) * self.n + 1)
        else:
            ks = range(self.n)
        eps = 1e-9
        return [k for k in ks if self.start_of(k) - eps <= x <= self.end_of(k) + eps]

    def has_pred(self, k: int) -> bool:
        """Whether section instance ``k`` has a section before it (an overlap)."""
        return self.repeat or k > 0

    def has_succ(self, k: int) -> bool:
        """Whether section instance ``k`` has a section after it (an overlap)."""
        return self.repeat or k < self.n - 1

    def model(self, k: int) -> SectionFem:
        """Return the FE model of section instance ``k`` (shared by instances two apart)."""
        key = (self._kind(k), self.has_pred(k), self.has_succ(k), k % 2)
        m = self._models.get(key)
        if m is None:
            kw = dict(self.kinds[key[0]][1])
            kw['evaluation_spans'] = None
            m = SectionFem(rise_start=self.incoming if key[1] else (),
                           rise_end=self.outgoing if key[2] else (), **kw)
            self._models[key] = m
        return m

    def overlaps(self, lo: float = 0.0, hi: float | None = None) -> list[tuple[float, float]]:
        """Return the overlaps [start, end] (m) meeting [lo, hi] (default: the line)."""
        if self.ov < 1:
            return []
        if hi is None:
            hi = self.length if not self.repeat else self.period
        out = []
        if self.repeat:
            ks = range(math.floor(lo / self.period) * self.n - 1,
                       (math.floor(hi / self.period) + 1) * self.n + 1)
        else:
            ks = range(self.n - 1)
        for k in ks:
            a, b = self.start_of(k + 1), self.end_of(k)
            if b >= lo and a <= hi:
                out.append((a, b))
        return out

    def _track_supports(self) -> np.ndarray:
        """Supports along the track: the finite line's, or one period's [0, period]."""
        if self.repeat:
            ks, hi = range(-1, self.n + 1), self.period
        else:
            ks, hi = range(self.n), math.inf
        pts = []
        for k in ks:
            j = self._kind(k)
            pts += (self.start_of(k) + self.lengths[j] * np.arange(self.counts[j] + 1)).tolist()
        pts = np.unique(np.round(np.asarray(pts), 9))
        return pts[(pts >= -1e-9) & (pts <= hi + 1e-9)]

    # ------------------------------------------------------------------ interface
    @property
    def length(self) -> float:
        """Length of the line (m); infinite for a repeated chain."""
        return math.inf if self.repeat else self.end_of(self.n - 1)

    def geometry(self) -> LineGeometry:
        """Supports, droppers, sections and overlaps (one period of an endless chain)."""
        hi = self.period if self.repeat else self.length
        ks = range(-1, self.n + 1) if self.repeat else range(self.n)
        drp, secs = [], []
        for k in ks:
            j = self._kind(k)
            x0 = self.start_of(k)
            pos = np.asarray(self.kinds[j][1]['droppers']['positions'], dtype=float)
            L = self.lengths[j]
            for i in range(self.counts[j]):
                drp += [x0 + i * L + p for p in pos.tolist()]
            if 0 <= k < self.n:
                kw = self.kinds[j][1]
                secs.append({'name': self.kinds[j][0], 'start': x0, 'end': self.end_of(k),
                             'span': L, 'n_spans': self.counts[j], 'wire': k % 2 + 1,
                             'tension': float(kw['contact_wire']['tension'])})
        # Both sections' droppers in an overlap; the same positions listed once.
        drp = np.unique(np.round([d for d in drp if 0.0 <= d < hi], 9)).tolist()
        geo = LineGeometry(supports=self._t_supports.tolist(), droppers=drp, length=hi,
                           nominal_height=self.nominal_height,
                           period=self.period if self.repeat else None, sections=secs,
                           overlaps=[{'start': a, 'end': b, 'spans': self.ov}
                                     for a, b in self.overlaps(0.0, hi)
                                     if not (self.repeat and a >= hi - 1e-9)])
        return geo

    def evaluation_window(self):
        """Track positions [first, last) of the evaluated spans (endless: to infinity)."""
        if self._eval is None:
            return None
        a, b = self._eval
        sup = self._t_supports
        if self.repeat:
            nper = sup.size - 1

            def at(i):
                q, r = divmod(i, nper)
                return q * self.period + float(sup[r])
            return at(a), math.inf
        return float(sup[a]), float(sup[b])

    def _activate(self, k: int, x_loc: float, force: float) -> SectionFem:
        m = self.model(k)
        m.reset(min(max(x_loc, 0.0), m.length), force)
        self.active[k] = m
        return m

    def reset(self, x0: float, static_force: float) -> None:
        """Settle statically under ``static_force`` at ``x0``.

        Where two wires are over ``x0``, the force goes to the lower one in its static
        shape (shared equally when they are within 1 mm): a start-up approximation,
        as a run starts at rest anyway.
        """
        self.active = {}
        x0 = float(x0)
        ks = self.covering(x0)
        if not ks:
            raise ValueError(f'contact point {x0:g} m is outside the line')
        heights = []
        for k in ks:
            m = self._activate(k, x0 - self.start_of(k), 0.0)
            heights.append(m.wire()[0])
        low = min(heights)
        share = [h <= low + 1e-3 for h in heights]
        for k, on in zip(ks, share):
            if on and static_force:
                self._activate(k, x0 - self.start_of(k), static_force / sum(share))
        self.pos = x0
        self.last_force = float(static_force)
        self._forces = [0.0] * self.wire_slots
        for k, on in zip(ks, share):
            if on:
                self._forces[k % 2] = float(static_force) / sum(share)
        self._read_states()

    def prepare(self, dt: float) -> None:
        """Build and factorise every section model a run meets (at most 2 per section)."""
        ks = range(-1, self.n + 1) if self.repeat else range(self.n)
        for k in ks:
            self.model(k).prepare(dt)

    def _read_states(self) -> None:
        st: list = [None] * self.wire_slots
        for k, m in self.active.items():
            st[k % 2] = m.wire()
        self._states = st

    def wire_states(self) -> list[tuple[float, float] | None]:
        """Per wire slot: (height, rate along the path) at the contact point, or None."""
        return list(self._states)

    def wire_forces(self) -> list[float]:
        """Per wire slot: the contact force of the last step (N)."""
        return list(self._forces)

    def wire(self) -> tuple[float, float]:
        """Return the lower wire's height and rate at the contact point (tools' view)."""
        present = [s for s in self._states if s is not None]
        return min(present, key=lambda s: s[0])

    def step(self, dt: float, x_next: float, force: float) -> None:
        """Advance under one total force: only where one wire is over the panhead."""
        ks = self.covering(float(x_next))
        if len(ks) > 1:
            raise ValueError(f'{x_next:g} m is in an overlap: the line needs one force per '
                             'contact wire (step_wires)')
        f = [0.0] * self.wire_slots
        f[ks[0] % 2] = float(force)
        self.step_wires(dt, x_next, f)

    def step_wires(self, dt: float, x_next: float, forces) -> None:
        """Advance by ``dt`` to ``x_next``, wire slot i under ``forces[i]`` (N)."""
        x = float(x_next)
        self._advance_chain(x)
        fs = [0.0] * self.wire_slots
        for k, m in self.active.items():
            f = float(forces[k % 2])
            m.step(dt, x - self.start_of(k), f)
            fs[k % 2] = m.last_force
        self._forces = fs
        self.last_force = sum(fs)
        self.pos = x
        self._read_states()

    def _chain_change(self, x: float) -> tuple[list[int], list[int]]:
        """Return the sections passed and the sections reached at ``x``."""
        passed = [k for k in self.active if self.end_of(k) < x - 1e-9]
        return passed, [k for k in self.covering(x) if k not in self.active]

    def _advance_chain(self, x: float) -> None:
        """Release the sections passed and take up the ones reached at ``x``."""
        passed, reached = self._chain_change(x)
        for k in passed:
            del self.active[k]     # passed: it can no longer act on the panhead
        for k in reached:   # reached: at rest in its static shape until now
            self._activate(k, self.pos - self.start_of(k), 0.0)

    def predict_ahead(self, dt: float, xs) -> bool:
        """Solve each section's next predictor now (FemCatenary.predict_ahead).

        Not where the chain changes at the next step: a section taken up there starts
        from its static shape when it is reached, so it is solved in that step.
        """
        passed, reached = self._chain_change(float(xs[0]))
        if passed or reached:
            return False
        for m in self.active.values():
            m.predict_ahead(dt)
        return True

    def coupled_step(self, dt: float, x_next: float, panto) -> float:
        """Advance line, contacts and a linear pantograph together (monolithic Newmark).

        As :meth:`.fem.FemCatenary.coupled_step`, with one penalty contact per wire: the
        head's free height is lowered by the other wire's force times the head's
        compliance, and the two sections' implicit contacts are solved in turn until
        the forces agree to 1e-10 N (the coupling factor is kc ch / (1 + kc (ch + g)),
        about 2e-3 at 1 ms, so a few sweeps). Returns the contact force (N, the sum).
        """
        x = float(x_next)
        self._advance_chain(x)
        zf, ch = panto.predict(dt)
        preps = []
        for k in sorted(self.active):
            m = self.active[k]
            fac = m.factor(dt)
            preps.append((k, m, fac, m._predicted(fac), *m._element(x - self.start_of(k))))
        F = [self._forces[k % 2] for k, *_ in preps]
        done = [None] * len(preps)
        for _ in range(50):
            change = 0.0
            for i, (_, m, fac, u_lin, e, sl, N6, _) in enumerate(preps):
                slack = m.slack
                other = sum(F) - F[i]
                u_new, f = m._solve(fac, u_lin.copy(), e, sl, N6, (zf - ch * other, ch))
                done[i] = (u_new, m.slack, m._s_next)
                m.slack = slack
                change = max(change, abs(f - F[i]))
                F[i] = f
            if change < 1e-10 or len(preps) == 1:
                break
        else:
            raise RuntimeError(f"the two wires' contacts did not settle at {x:g} m")
        fs = [0.0] * self.wire_slots
        for (k, m, _, _, _, sl, N6, dN6), (u_new, slack, s_next), f in zip(preps, done, F):
            m.slack, m._s_next = slack, s_next
            x_loc = x - self.start_of(k)
            speed = (x_loc - m.pos) / dt
            m._newmark_update(dt, u_new)
            m.t += dt
            m.pos = x_loc
            m.speed = speed
            m.last_force = f
            m._wz, m._wv = m._wire_at(sl, N6, dN6, m.u, m.v, speed)
            m._wzs[0] = (m._wz, m._wv)
            m.positions[0] = m.pos
            fs[k % 2] = f
        total = sum(F)
        panto.finish(total)
        self._forces = fs
        self.last_force = total
        self.pos = x
        self._read_states()
        return total

    def supports_from(self, x0: float, x1: float) -> np.ndarray:
        """Return the supports (m) from the one at or before ``x0`` to two past ``x1``."""
        sup = self._t_supports
        if not self.repeat:
            i0 = max(int(np.searchsorted(sup, x0 + 1e-9)) - 1, 0)
            i1 = min(int(np.searchsorted(sup, x1 - 1e-9)) + 2, sup.size - 1)
            return sup[i0:i1 + 1].copy()
        one = sup[:-1]
        q0, q1 = math.floor(x0 / self.period), math.floor(x1 / self.period) + 1
        allx = np.concatenate([q * self.period + one for q in range(q0, q1 + 1)])
        i0 = max(int(np.searchsorted(allx, x0 + 1e-9)) - 1, 0)
        i1 = int(np.searchsorted(allx, x1 - 1e-9)) + 2
        return allx[i0:i1 + 1].copy()

    def support_uplift_at(self, xs: np.ndarray) -> np.ndarray:
        """Contact-wire displacement from its static shape at supports ``xs`` (m).

        At an overlap's supports, the larger of the two wires'; supports of no section
        being modelled read 0.
        """
        xs = np.atleast_1d(np.asarray(xs, dtype=float))
        out = np.zeros(xs.size)
        for k, m in self.active.items():
            loc = xs - self.start_of(k)
            j = np.rint(loc / m.span).astype(int)
            ok = (j >= 0) & (j < m.support_nodes.size) & (np.abs(loc - j * m.span) < 1e-6)
            if ok.any():
                out[ok] = np.maximum(out[ok], m.u[4 * m.support_nodes[j[ok]]])
        return out

    # ------------------------------------------------------------------ config
    @classmethod
    def from_params(cls, p: ParamReader, name: str = '') -> 'OverlapLine':
        """Build from a config with ``line: {sections: [...], overlap: {...}}``.

        ``overlap``: ``spans`` (spans shared by consecutive sections, 0: none, allowed
        for a single finite section only) and ``heights`` (``outgoing`` and ``incoming``,
        ``spans + 1`` heights each in m, at the overlap's supports in track order).
        Each section is the config's parameters with its own keys laid over them, as for
        ``line.sections`` (base.read_sections), and may change anything a section of
        its own has: wires, tensions, spans, droppers, supports.
        """
        line = p.section('line')
        ov = line.section('overlap')
        spans = ov.integer('spans', minimum=0)
        h = ov.section('heights', {})
        out = h.vector('outgoing', [], nonneg=True)
        inc = h.vector('incoming', [], nonneg=True)
        h.done()
        ov.done()
        rest = {k: v for k, v in line.data.items() if k != 'overlap'}
        q = ParamReader(dict(p.data, line=rest), p.where)
        repeat, secs = read_sections(q)
        if p.has('window'):
            # The moving window's settings (a single-section config's) are not used: a
            # line with overlaps models every tension section whole.
            w = p.section('window')
            if w.boolean('moving', False):
                raise ConfigError(f'{w.where}: moving: a line with overlaps models every '
                                  'tension section whole (no moving window)')
            for key in w.data:
                w.has(key)
        items = secs if secs is not None else [('section 1', q)]
        kws = []
        for sec_name, sp in items:
            kw = FemCatenary.read_params(sp, name)
            if sp is not q:
                sp.done()
            kw.pop('evaluation_spans', None)
            kws.append((sec_name, kw))
        obj = cls(kws, spans=spans, outgoing=out, incoming=inc, repeat=repeat, name=name,
                  where=p.where, nominal_height=p.number('nominal_height', 5.3,
                                                         positive=True))
        # The line-wide keys, read on the whole config (so every key is checked once).
        total = math.inf if repeat else obj._t_supports.size - 1
        base = FemCatenary.read_params(p, name, total_spans=total)
        obj._eval = base['evaluation_spans']
        return obj
