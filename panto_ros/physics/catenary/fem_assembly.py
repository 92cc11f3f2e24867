"""The FE line as built: mesh, banded mass and stiffness, static shape, parameters.

The plane EN 50318 reference line (config/catenaries/en50318_reference.yaml): contact
and messenger wires as tensioned Euler-Bernoulli beams (:mod:`.beam`) on one mesh with
a node at every support and dropper, tension-only droppers, steady arms and messenger
supports as springs with lumped mass, Rayleigh damping, presag statics. The spans may
differ in length and dropper layout (a line of sections, ``SECTION_KEYS``).
:class:`FemLine` is what :class:`.fem.FemCatenary` steps; docs/en50318.md gives the
model and its figures.
"""

from __future__ import annotations

import bisect
import copy
import math

import numpy as np
from scipy.linalg import lapack
import scipy.sparse

from panto_ros.physics.catenary import beam
from panto_ros.physics.catenary.base import LineGeometry, read_sections
from panto_ros.physics.catenary.deviation import InfeasibleDeviation
from panto_ros.physics.params import ConfigError, ParamReader

G = 9.81  # m/s^2
KD = 5  # half-bandwidth of the interleaved [wc, thc, wm, thm] numbering
ELEMENTS_PER_WAVELENGTH = 6


#: What the sections of an FE line may change: their spans and dropper layout. A change
#: of wire, tension or support is a new tension section, which on a real line starts
#: at an overlap span where two contact wires run side by side, each anchored: a line
#: given ``line.overlap`` is such a chain (:mod:`.overlap`); without it the sections
#: are parts of one tension section.
SECTION_KEYS = ('n_spans', 'span', 'droppers.positions', 'where', 'name')


def _check_sections(base: dict, sections: list[tuple[str, dict]]) -> None:
    """Raise if a section changes anything but its spans and dropper positions."""
    def flat(kw, prefix=''):
        out = {}
        for k, v in kw.items():
            if isinstance(v, dict):
                out.update(flat(v, f'{prefix}{k}.'))
            else:
                out[prefix + k] = v
        return out

    ref = flat(base)
    for _name, kw in sections:
        for key, value in flat(kw).items():
            if key in SECTION_KEYS or key == 'evaluation_spans':
                continue
            same = (np.array_equal(value, ref[key]) if isinstance(value, np.ndarray)
                    else value == ref[key])
            if not same:
                raise ConfigError(
                    f"{kw['where']}: {key!r} differs from the line's ({value!r} against "
                    f"{ref[key]!r}): the FE line's sections may differ only in their spans "
                    'and dropper positions; a change of wire, tension or support is a '
                    'tension section boundary, an overlap span of two contact wires (the '
                    'FE line, model: fem, takes those as line.overlap)')


def section_layout(sections: list[tuple[str, dict]]) -> tuple[list, list[dict]]:
    """Return the spans, (length, dropper positions) each, and the sections' extents."""
    layout, info, x0 = [], [], 0.0
    for name, kw in sections:
        n, L = kw['n_spans'], kw['span']
        pos = np.asarray(kw['droppers']['positions'], dtype=float)
        layout += [(L, pos)] * n
        info.append({'name': name, 'start': x0, 'end': x0 + n * L, 'span': L, 'n_spans': n})
        x0 += n * L
    return layout, info


def _tail_spans(w: ParamReader):
    """Read ``window.tail_spans``: one count for both open ends, or [behind, ahead]."""
    if isinstance(w.data.get('tail_spans'), (list, tuple)):
        v = w.vector('tail_spans', length=2, minimum=0)
        if not all(float(x).is_integer() for x in v):
            raise ConfigError(f"{w.where}: 'tail_spans' must be whole spans, got {v.tolist()}")
        return (int(v[0]), int(v[1]))
    return w.integer('tail_spans', 6, minimum=0)


def _read_wire(p: ParamReader, key: str) -> dict:
    """Read a wire (``contact_wire`` or ``messenger``): mass, tension, bending stiffness."""
    w = p.section(key)
    out = {'mass': w.number('mass', positive=True),
           'tension': w.number('tension', positive=True),
           'bending_stiffness': w.number('bending_stiffness', positive=True)}
    w.done()
    return out


def _read_droppers(p: ParamReader) -> dict:
    """Read ``droppers``: positions in the span, stiffness, mass and clamp masses."""
    d = p.section('droppers')
    droppers = {'positions': d.vector('positions'),
                'stiffness': d.number('stiffness', positive=True),
                'mass': d.number('mass', 0.0, nonneg=True),
                'clamp_mass_contact': d.number('clamp_mass_contact', 0.0, nonneg=True),
                'clamp_mass_messenger': d.number('clamp_mass_messenger', 0.0, nonneg=True)}
    d.done()
    if droppers['positions'].size == 0:
        raise ConfigError(f'{d.where}: positions must list at least one dropper')
    return droppers


def _read_supports(p: ParamReader) -> tuple[dict, dict]:
    """Read ``steady_arm`` and ``messenger_support``: stiffness and mass of each."""
    sa = p.section('steady_arm')
    arm = {'stiffness': sa.number('stiffness', nonneg=True),
           'mass': sa.number('mass', 0.0, nonneg=True)}
    sa.done()
    ms = p.section('messenger_support')
    sup = {'stiffness': ms.number('stiffness', positive=True),
           'mass': ms.number('mass', 0.0, nonneg=True)}
    ms.done()
    return arm, sup


def _read_evaluation_spans(p: ParamReader, total_spans: int) -> tuple[int, int] | None:
    """Read ``evaluation_spans``, [first, last) within ``total_spans``, or None."""
    if not p.has('evaluation_spans'):
        return None
    ev = p.vector('evaluation_spans', length=2, minimum=0, maximum=total_spans)
    if not ev[0] < ev[1]:
        raise ConfigError(f"{p.where}: 'evaluation_spans' must be [first, last) "
                          f'with first < last, got {ev.tolist()}')
    return (int(ev[0]), int(ev[1]))


def _band_to_csr(Mb: np.ndarray) -> scipy.sparse.csr_matrix:
    """Return the symmetric band ``Mb`` (lower storage, ``KD``) as a full CSR matrix."""
    nd = Mb.shape[1]
    offs = list(range(-KD, KD + 1))
    data = np.zeros((2 * KD + 1, nd))
    for d in range(KD + 1):
        data[KD + d, d:] = Mb[d, :nd - d]   # superdiagonal d: column j = row + d
        data[KD - d, :nd - d] = Mb[d, :nd - d]
    Mc = scipy.sparse.dia_matrix((data, offs), shape=(nd, nd)).tocsr()
    Mc.eliminate_zeros()
    Mc.sort_indices()
    return Mc


class FemLine:
    """Contact and messenger wires as tensioned beams with tension-only droppers, at rest.

    The mesh, the banded K and M (lower storage, ``KD``), the open ends' damping and
    the static shape the dynamics run about; :class:`.fem.FemCatenary` adds the step.
    """

    def __init__(self, *, n_spans: int, span: float, contact_wire: dict, messenger: dict,
                 droppers: dict, steady_arm: dict, messenger_support: dict,
                 system_height: float = 1.2, presag: float = 0.0,
                 alpha: float = 0.0, beta: float = 0.0, element_length: float = 0.5,
                 band: float = 20.0, evaluation_spans: tuple[int, int] | None = None,
                 contact_stiffness: float = 50_000.0, coupling: str = 'force',
                 nominal_height: float = 5.3, gravity: float = G, name: str = '',
                 open_ends: tuple[bool, bool] = (False, False), absorber_length=0.0,
                 absorber_strength=0.0, coarse_spans=(0, 0), coarse_element=2.2,
                 where: str = 'fem',
                 layout: list[tuple[float, list[float]]] | None = None,
                 sections: list[dict] | None = None, deviation=None):
        self.name = name
        self.cw = dict(contact_wire)
        self.mw = dict(messenger)
        self._lay_out_spans(n_spans, span, droppers['positions'], layout, sections, deviation)
        self._take_springs(droppers, steady_arm, messenger_support)
        self.system_height = float(system_height)
        self.presag = float(presag)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.element_length = float(element_length)
        self.band = float(band)
        self.evaluation_spans = evaluation_spans
        self.contact_stiffness = float(contact_stiffness)
        if coupling not in ('head', 'force'):
            raise ConfigError(f"{where}: 'coupling' must be 'head' or 'force', got {coupling!r}")
        self.coupling = coupling
        self.nominal_height = float(nominal_height)
        self.gravity = float(gravity)
        self._take_open_ends(open_ends, absorber_length, absorber_strength, coarse_spans,
                             coarse_element)
        self._check(where)
        self._mesh()
        self._assemble()
        self._static_shape(where)
        self._static = None
        if deviation is not None and deviation.length_error:
            self._dropper_length_errors(deviation.dropper_length_errors(self.n_droppers),
                                        where)

    def _lay_out_spans(self, n_spans, span, positions, layout, sections, deviation) -> None:
        """Take the spans: (length, dropper positions from its support) each, in order.

        Spans of differing length and dropper layout (a line of sections, or a window of
        one) come as ``layout``; ``span``, ``n_spans`` and ``droppers.positions`` then
        describe the first.
        """
        self.dropper_pos = np.asarray(positions, dtype=float)
        if layout is None:
            layout = [(float(span), self.dropper_pos)] * int(n_spans)
        self.span_lengths = np.array([float(L) for L, _ in layout])
        self.span_droppers = [np.asarray(pos, dtype=float) for _, pos in layout]
        #: The line as built (:class:`.deviation.Deviation`), or None: the design.
        self.deviation = deviation
        #: The track position (m) of this line's x = 0: a window's (deviation.py), or 0.
        self.track_offset = float(getattr(deviation, 'offset', 0.0))
        if deviation is not None:
            self.span_droppers = deviation.dropper_positions(self.span_droppers)
        self.n_spans = len(layout)
        self.span = float(self.span_lengths[0])
        self.dropper_pos = self.span_droppers[0]
        #: The sections for ``geometry()`` (name, start, end, span, n_spans), or [].
        self.sections = list(sections or [])

    def _take_springs(self, droppers: dict, steady_arm: dict, messenger_support: dict) -> None:
        """Take the droppers, steady arms and messenger supports: stiffness and mass."""
        self.k_dropper = float(droppers['stiffness'])
        self.dropper_mass = float(droppers.get('mass', 0.0))
        self.clamp_c = float(droppers.get('clamp_mass_contact', 0.0))
        self.clamp_m = float(droppers.get('clamp_mass_messenger', 0.0))
        self.k_arm = float(steady_arm['stiffness'])
        self.m_arm = float(steady_arm.get('mass', 0.0))
        self.k_sup = float(messenger_support['stiffness'])
        self.m_sup = float(messenger_support.get('mass', 0.0))

    def _take_open_ends(self, open_ends, absorber_length, absorber_strength, coarse_spans,
                        coarse_element) -> None:
        """Take the open ends: a window cut out of a longer line (see window.py).

        An open end has no anchor but the support's springs, the wires' wave impedances
        as dashpots and a damping layer; the values are per end (rear, front), one value
        serving both.
        """
        self.open_ends = (bool(open_ends[0]), bool(open_ends[1]))
        self.absorber_length = tuple(float(v) for v in np.broadcast_to(absorber_length, 2))
        self.absorber_strength = tuple(float(v) for v in np.broadcast_to(absorber_strength, 2))
        # The outer spans of each open end meshed with one element per dropper interval
        # (an absorbing tail, window.py: only waves below its mesh cut-off reach it).
        self.coarse_spans = tuple(int(v) for v in np.broadcast_to(coarse_spans, 2))
        self.coarse_element = float(coarse_element)

    # ------------------------------------------------------------------ building
    def _check(self, where: str) -> None:
        for label, w in (('contact_wire', self.cw), ('messenger', self.mw)):
            for key in ('mass', 'tension', 'bending_stiffness'):
                if not (key in w and w[key] > 0):
                    raise ConfigError(f'{where}: {label}.{key} must be > 0, '
                                      f'got {w.get(key)!r}')
        checked = set()
        for L, pos in zip(self.span_lengths.tolist(), self.span_droppers):
            if (L, tuple(pos.tolist())) in checked:
                continue
            checked.add((L, tuple(pos.tolist())))
            for i, x in enumerate(pos):
                if not 0.0 < x < L:
                    raise ConfigError(f'{where}: droppers.positions[{i}] = {x:g} m is '
                                      f'outside its span (0, {L:g}) m')
            if np.any(np.diff(pos) <= 0):
                raise ConfigError(f'{where}: droppers.positions must increase, '
                                  f'got {pos.tolist()}')
        if not self.k_dropper > 0:
            raise ConfigError(f'{where}: droppers.stiffness must be > 0, '
                              f'got {self.k_dropper!r}')
        c_min = min(math.sqrt(self.cw['tension'] / self.cw['mass']),
                    math.sqrt(self.mw['tension'] / self.mw['mass']))
        h_max = c_min / (self.band * ELEMENTS_PER_WAVELENGTH)
        if self.element_length > h_max * (1 + 1e-9):
            raise ConfigError(
                f'{where}: mesh.element_length = {self.element_length:g} m is too coarse for '
                f'the {self.band:g} Hz band: the slowest wave ({c_min:.1f} m/s) needs '
                f'<= {h_max:.3f} m ({ELEMENTS_PER_WAVELENGTH} elements per wavelength)')
        if abs(self.presag) * self.span_lengths.max() >= 0.5 * self.system_height:
            raise ConfigError(f'{where}: presag = {self.presag:g} of the span is not '
                              f'compatible with the system height {self.system_height:g} m')

    def _mesh(self) -> None:
        nodes = [0.0]
        starts = np.concatenate([[0.0], np.cumsum(self.span_lengths)])
        ns = self.n_spans
        cr, cf = self.coarse_spans
        for i, (x0, L, pos) in enumerate(zip(starts.tolist(), self.span_lengths.tolist(),
                                             self.span_droppers)):
            breaks = [0.0, *pos.tolist(), L]
            coarse = i < cr or i >= ns - cf
            for a, b in zip(breaks[:-1], breaks[1:]):
                h = self.coarse_element if coarse else self.element_length
                n = max(1, math.ceil((b - a) / h - 1e-9))
                for k in range(1, n + 1):
                    nodes.append(x0 + a + (b - a) * k / n)
        self.x = np.asarray(nodes)
        self.x_list = self.x.tolist()
        nn = self.x.size
        self.nn = nn
        self.ndof = 4 * nn

        def node_at(xq):
            i = int(np.argmin(np.abs(self.x - xq)))
            if abs(self.x[i] - xq) > 1e-6:
                raise AssertionError(f'no node at {xq}')
            return i

        self.support_x = starts
        self.support_nodes = np.array([node_at(x) for x in self.support_x])
        dx = [x0 + p for x0, pos in zip(starts.tolist(), self.span_droppers) for p in pos]
        self.dropper_x = np.asarray(dx)
        self.dropper_nodes = np.array([node_at(x) for x in dx])
        self.n_droppers = self.dropper_x.size
        self.d_c = 4 * self.dropper_nodes
        self.d_m = 4 * self.dropper_nodes + 2
        self.inner_supports = self.support_nodes[1:-1]
        # Supports with their steady arm and messenger support springs: the inner ones,
        # and an open end's (the line goes on through it).
        sprung = [self.support_nodes[0]] if self.open_ends[0] else []
        sprung += self.inner_supports.tolist()
        sprung += [self.support_nodes[-1]] if self.open_ends[1] else []
        self.sprung_supports = np.asarray(sprung, dtype=int)
        fixed = [] if self.open_ends[0] else [0, 2]
        fixed += [] if self.open_ends[1] else [4 * (nn - 1), 4 * (nn - 1) + 2]
        self.fixed = np.asarray(fixed, dtype=int)
        self.fixed_set = set(self.fixed.tolist())

    def _assemble(self) -> None:
        nd, n = self.ndof, self.nn
        Kb = np.zeros((KD + 1, nd))
        Mb = np.zeros((KD + 1, nd))

        def add(B, i, j, v):
            if i < j:
                i, j = j, i
            B[i - j, j] += v

        for wire, off in ((self.cw, 0), (self.mw, 2)):
            for e in range(n - 1):
                h = self.x[e + 1] - self.x[e]
                ke = beam.stiffness(h, wire['bending_stiffness'], wire['tension'])
                me = beam.mass(h, wire['mass'])
                dofs = (4 * e + off, 4 * e + off + 1, 4 * e + 4 + off, 4 * e + 5 + off)
                for a in range(4):
                    for b in range(a + 1):
                        add(Kb, dofs[a], dofs[b], ke[a, b])
                        add(Mb, dofs[a], dofs[b], me[a, b])
        k = self.k_dropper
        for c, m in zip(self.d_c, self.d_m):
            Kb[0, c] += k
            Kb[0, m] += k
            add(Kb, m, c, -k)
            Mb[0, c] += self.clamp_c + 0.5 * self.dropper_mass
            Mb[0, m] += self.clamp_m + 0.5 * self.dropper_mass
        for s in self.sprung_supports:
            Kb[0, 4 * s] += self.k_arm
            Mb[0, 4 * s] += self.m_arm
            Kb[0, 4 * s + 2] += self.k_sup
            Mb[0, 4 * s + 2] += self.m_sup
        for f in self.fixed:
            for B in (Kb, Mb):
                B[:, f] = 0.0
                for d in range(1, KD + 1):
                    if f - d >= 0:
                        B[d, f - d] = 0.0
        self.Kb = np.asfortranarray(Kb)
        self.Mb = np.asfortranarray(Mb)
        # The per-step product with M as CSR: M has 5 nonzeros per row (the wires are not
        # coupled in it), against 11 in the band, and scipy's CSR kernel has no per-column
        # call overhead (about 2.5x faster than BLAS dsbmv here).
        self.Mcsr = _band_to_csr(Mb)
        self._absorbers()

    def _absorbers(self) -> None:
        """Diagonal damping of the open ends: wave-impedance dashpots and a damping layer.

        A taut string ending in a dashpot of its impedance sqrt(T rho) takes a wave in
        without reflection; the wires are tensioned beams coupled by droppers, so the
        match is not exact at low frequency and a mass-proportional layer alpha(d) rho
        (quadratic ramp from 0 to ``absorber_strength`` over ``absorber_length``) damps
        the waves before they reach it (its outer ``coarse_spans`` may be meshed
        coarsely: window.py's tail); the lumped form alpha rho h per node serves any
        mesh. Stored as (dof slice, coefficients) per end, the form the predictor adds
        to its right-hand side.
        """
        self.cx_parts = []
        if not any(self.open_ends):
            return
        n = self.nn
        h = np.diff(self.x)
        lumped = np.zeros(n)
        lumped[:-1] += 0.5 * h
        lumped[1:] += 0.5 * h
        L = self.x[-1]
        for end, is_open in enumerate(self.open_ends):
            if not is_open:
                continue
            d = self.x if end == 0 else L - self.x
            c = np.zeros(self.ndof)
            if self.absorber_length[end] > 0:
                ramp = np.clip(1.0 - d / self.absorber_length[end], 0.0, None) ** 2
                alpha = self.absorber_strength[end] * ramp * lumped
                c[0::4] += alpha * self.cw['mass']
                c[2::4] += alpha * self.mw['mass']
            node = 0 if end == 0 else n - 1
            c[4 * node] += math.sqrt(self.cw['tension'] * self.cw['mass'])
            c[4 * node + 2] += math.sqrt(self.mw['tension'] * self.mw['mass'])
            nz = np.flatnonzero(c)
            sl = slice(int(nz[0]), int(nz[-1]) + 1)
            self.cx_parts.append((sl, c[sl].copy()))

    def design_height(self, x: np.ndarray) -> np.ndarray:
        """Contact-wire design height at ``x`` (m): level, or a parabolic presag."""
        x = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(self.support_x, x, side='right') - 1, 0, self.n_spans - 1)
        L = self.span_lengths[i]
        s = x - self.support_x[i]
        return -4.0 * self.presag * L * s * (L - s) / L ** 2

    def messenger_support_heights(self) -> np.ndarray:
        """Messenger heights at the supports (m): the system height above the contact wire."""
        return np.full(self.support_nodes.size, self.system_height)

    def _wire_matrices(self, wire: dict, off: int) -> tuple:
        """Return one wire's stiffness (CSR) and gravity load on the mesh, built once.

        They depend on the mesh only, so a line as built (:meth:`as_built`) shares them.
        """
        cache = self.__dict__.setdefault('_wire_mats', {})
        if off in cache:
            return cache[off]
        n = self.nn
        rows, cols, vals = [], [], []
        f = np.zeros(2 * n)
        for e in range(n - 1):
            h = self.x[e + 1] - self.x[e]
            ke = beam.stiffness(h, wire['bending_stiffness'], wire['tension'])
            d = np.arange(2 * e, 2 * e + 4)
            rows.append(np.repeat(d, 4))
            cols.append(np.tile(d, 4))
            vals.append(ke.ravel())
            f[d] += beam.load(h, -wire['mass'] * self.gravity)
        K = scipy.sparse.csr_matrix((np.concatenate(vals),
                                     (np.concatenate(rows), np.concatenate(cols))),
                                    shape=(2 * n, 2 * n))
        cache[off] = (K, f)
        return K, f

    def _wire_static(self, wire: dict, off: int, held: np.ndarray, heights: np.ndarray,
                     point_loads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solve one wire held at nodes ``held``; return (w, theta) and the reactions."""
        import scipy.sparse.linalg
        n = self.nn
        K, f = self._wire_matrices(wire, off)
        f = f.copy()
        f[0::2] += point_loads
        wdofs = 2 * held
        free = np.setdiff1d(np.arange(2 * n), wdofs)
        u = np.zeros(2 * n)
        u[wdofs] = heights
        Kff = K[free][:, free].tocsc()
        u[free] = scipy.sparse.linalg.spsolve(Kff, f[free] - K[free][:, wdofs] @ heights)
        reactions = K[wdofs] @ u - f[wdofs]
        return u, reactions

    def _static_shape(self, where: str) -> None:
        n = self.nn
        g = self.gravity
        # Contact wire: held at design heights at droppers and supports.
        held = np.concatenate([self.support_nodes, self.dropper_nodes])
        heights = self.design_height(self.x[held])
        if self.deviation is not None:  # the contact wire as built (deviation.py)
            heights = heights + self.deviation.heights(self.x[held])
        loads = np.zeros(n)
        loads[self.dropper_nodes] -= (self.clamp_c + 0.5 * self.dropper_mass) * g
        loads[self.sprung_supports] -= self.m_arm * g
        uc, rc = self._wire_static(self.cw, 0, held, heights, loads)
        ns = self.support_nodes.size
        self.arm_static_force = rc[:ns]
        t0 = rc[ns:]
        for i, t in enumerate(t0):
            if t <= 0:
                why = (f'presag {self.presag:g}' if self.deviation is None else
                       f'the geometry deviation ({self.deviation.where}, seed '
                       f'{self.deviation.seed})')
                error = ConfigError if self.deviation is None else InfeasibleDeviation
                x = self.dropper_x[i] + self.track_offset
                raise error(f'{where}: the dropper at {x:g} m would be in '
                            f'compression ({t:.1f} N) in the static shape: {why} is not '
                            'feasible')
        self.T0 = t0
        # Messenger: carries the dropper tensions (plus its clamps) from its supports.
        loads = np.zeros(n)
        loads[self.dropper_nodes] -= t0 + (self.clamp_m + 0.5 * self.dropper_mass) * g
        loads[self.sprung_supports] -= self.m_sup * g
        um, rm = self._wire_static(self.mw, 2, self.support_nodes,
                                   self.messenger_support_heights(), loads)
        self.support_static_force = rm
        self.dropper_length = um[0::2][self.dropper_nodes] - uc[0::2][self.dropper_nodes]
        if np.any(self.dropper_length <= 0):
            i = int(np.argmin(self.dropper_length))
            raise ConfigError(f'{where}: the dropper at {self.dropper_x[i]:g} m would have '
                              f'length {self.dropper_length[i]:.3f} m: system_height '
                              f'{self.system_height:g} m is too small')
        z0 = np.zeros(self.ndof)
        z0[0::4] = uc[0::2]
        z0[1::4] = uc[1::2]
        z0[2::4] = um[0::2]
        z0[3::4] = um[1::2]
        self.z0 = z0

    def _dropper_length_errors(self, delta: np.ndarray, where: str) -> None:
        """Lengthen dropper i by ``delta[i]`` (m) and settle the line on its springs.

        At the design positions a dropper longer by d pulls with k d less; the line, with
        its droppers, steady arms and messenger supports as springs (the stiffness the
        dynamics use), settles under that change to a new static shape and new dropper
        tensions, about which the dynamics then run. (``arm_static_force`` and
        ``support_static_force`` stay those of the held shape before the errors.)
        """
        k = self.k_dropper
        self.T0 = self.T0 - k * delta
        b = np.zeros(self.ndof)
        b[self.d_c] -= k * delta
        b[self.d_m] += k * delta
        du = self._static_solve(b)
        ds = du[self.d_c] - du[self.d_m]
        t0 = self.T0 - k * ds
        if np.any(t0 <= 0):
            i = int(np.argmin(t0))
            x = self.dropper_x[i] + self.track_offset
            raise InfeasibleDeviation(
                f'{where}: with the dropper-length errors of the geometry deviation '
                f'({self.deviation.where}, seed {self.deviation.seed}) the dropper at '
                f'{x:g} m (its error {1e3 * delta[i]:+.1f} mm) would hang '
                'slack at rest, which this model does not build')
        self.T0 = t0
        self.z0 = self.z0 + du
        self.dropper_length = self.dropper_length - ds

    def as_built(self, deviation, where: str = 'fem') -> 'FemLine':
        """Return this line with ``deviation``'s heights and dropper-length errors.

        These change the static shape and the droppers' preloads only, not K or M, so
        the copy shares this line's mesh, matrices and static factor (and a
        :class:`.fem.FemCatenary`'s Newmark factors); its static shape is its own.
        Dropper-position errors move the mesh's nodes: build those lines anew.
        """
        if deviation.position_error:
            raise ValueError('dropper-position errors change the mesh: build the line anew')
        out = copy.copy(self)
        out.deviation = deviation
        out.track_offset = float(getattr(deviation, 'offset', 0.0))
        out._static_shape(where)
        if deviation.length_error:
            self._static_factor()
            out._static = self._static
            out._dropper_length_errors(deviation.dropper_length_errors(out.n_droppers),
                                       where)
        return out

    @classmethod
    def read_line(cls, p: ParamReader, name: str = '') -> tuple:
        """Read the line: (keywords, sections' (name, keywords) or None, window, repeat).

        ``window`` holds the ``window:`` keys (empty without one), with ``moving``.
        """
        repeat, secs = read_sections(p)
        section_kw = None
        if secs is not None:
            section_kw = []
            for sec_name, sp in secs:
                kw = cls.read_params(sp, name)
                sp.done()
                section_kw.append((sec_name, kw))
        window = {}
        if p.has('window'):
            w = p.section('window')
            window = {'moving': w.boolean('moving', False),
                      'behind': w.integer('behind', 2, minimum=1),
                      'ahead': w.integer('ahead', 3, minimum=1),
                      'absorber_spans': w.integer('absorber_spans', 4, minimum=0),
                      'tail_spans': _tail_spans(w),
                      'tail_element': w.number('tail_element', 2.2, positive=True)}
            w.done()
        total = None
        if section_kw is not None:  # an endless line evaluates past its sequence's spans
            total = math.inf if repeat else sum(k['n_spans'] for _, k in section_kw)
        kw = cls.read_params(p, name, total)
        if section_kw is not None:
            _check_sections(kw, section_kw)
        return kw, section_kw, window, repeat

    @staticmethod
    def read_params(p: ParamReader, name: str = '', total_spans: int | None = None) -> dict:
        """Read and check the line's parameters; returns the constructor's keywords.

        ``total_spans`` bounds ``evaluation_spans`` (default: ``spans.number``).
        """
        sp = p.section('spans')
        n_spans = sp.integer('number', minimum=2)
        span = sp.number('length', positive=True)
        sp.done()
        cw = _read_wire(p, 'contact_wire')
        mw = _read_wire(p, 'messenger')
        droppers = _read_droppers(p)
        arm, sup = _read_supports(p)
        dm = p.section('damping', {})
        alpha = dm.number('alpha', 0.0, nonneg=True)
        beta = dm.number('beta', 0.0, nonneg=True)
        dm.done()
        me = p.section('mesh', {})
        h = me.number('element_length', 0.5, positive=True)
        band = me.number('band', 20.0, positive=True)
        me.done()
        window = _read_evaluation_spans(p, n_spans if total_spans is None else total_spans)
        return dict(n_spans=n_spans, span=span, contact_wire=cw, messenger=mw,
                    droppers=droppers, steady_arm=arm, messenger_support=sup,
                    system_height=p.number('system_height', 1.2, positive=True),
                    presag=p.number('presag', 0.0, minimum=-0.01, maximum=0.01),
                    alpha=alpha, beta=beta, element_length=h, band=band,
                    evaluation_spans=window,
                    contact_stiffness=p.number('contact_stiffness', 50_000.0, positive=True),
                    coupling=p.string('coupling', 'force', choices=('head', 'force')),
                    nominal_height=p.number('nominal_height', 5.3, positive=True),
                    name=name, where=p.where)

    # ------------------------------------------------------------------ interface
    @property
    def length(self) -> float:
        """Length of the line (m)."""
        return float(self.support_x[-1])

    def geometry(self) -> LineGeometry:
        """Supports and droppers along the line (and its sections, if it has several)."""
        return LineGeometry(supports=self.support_x.tolist(),
                            droppers=self.dropper_x.tolist(), length=self.length,
                            nominal_height=self.nominal_height,
                            sections=[dict(s) for s in self.sections])

    def evaluation_window(self):
        """Track positions [first, last) of the evaluated spans."""
        if self.evaluation_spans is None:
            return None
        a, b = self.evaluation_spans
        return float(self.support_x[a]), float(self.support_x[b])

    def _element(self, xq: float):
        """Return element index, its 6-dof slice and the shape rows on that slice.

        The slice 4e:4e+6 holds (wc, thc, wm, thm) of node e and (wc, thc) of node
        e+1; the contact wire's Hermite functions sit at positions 0, 1, 4, 5.
        """
        # A rounding's tolerance at both ends: a section of an endless chain of sections
        # starts at q period + its offset, and the train's position there can come out
        # 4.5e-13 m short of it (300 km/h at 3780 m on en50318_overlap: the node died).
        if not -1e-9 <= xq <= self.length + 1e-9:
            raise ValueError(f'contact point {xq:g} m is outside the line [0, {self.length:g}]')
        xq = max(xq, 0.0)
        e = min(max(bisect.bisect_right(self.x_list, xq) - 1, 0), self.nn - 2)
        xa = self.x_list[e]
        h = self.x_list[e + 1] - xa
        xi = (xq - xa) / h
        n1, n2, n3, n4 = beam.shape(xi, h)
        d1, d2, d3, d4 = beam.shape_dx(xi, h)
        return (e, slice(4 * e, 4 * e + 6), np.array([n1, n2, 0.0, 0.0, n3, n4]),
                np.array([d1, d2, 0.0, 0.0, d3, d4]))

    def static_response(self, x0: float, force: float) -> np.ndarray:
        """Return the static displacement under ``force`` (N, up) at ``x0``, slack included."""
        self._static_factor()
        _, sl, N6, _ = self._element(x0)
        b = np.zeros(self.ndof)
        b[sl] = N6 * force
        return self._static_solve(b)

    def _static_factor(self) -> None:
        if self._static is None:
            Kb = self.Kb.copy()
            Kb[0, self.fixed] = 1.0
            chol, info = lapack.dpbtrf(Kb, lower=1)
            if info != 0:
                raise ValueError('stiffness matrix not positive definite: the line needs '
                                 'its anchors and supports')
            nd = self.n_droppers
            D = np.zeros((self.ndof, nd))
            D[self.d_c, np.arange(nd)] = 1.0
            D[self.d_m, np.arange(nd)] = -1.0
            Gd = lapack.dpbtrs(chol, D, lower=1)[0]
            self._static = (chol, Gd, Gd[self.d_c] - Gd[self.d_m])

    def _static_solve(self, b: np.ndarray) -> np.ndarray:
        """Return the static displacement under the nodal load ``b``, slack included."""
        self._static_factor()
        chol, Gd, H = self._static
        b = b.copy()
        b[self.fixed] = 0.0
        u_lin = lapack.dpbtrs(chol, b, lower=1)[0]
        s_lin = u_lin[self.d_c] - u_lin[self.d_m]
        k = self.k_dropper
        S = np.zeros(0, dtype=int)
        r = np.zeros(0)
        for _ in range(50):
            t = self.T0 - k * (s_lin + H[:, S] @ r)
            t[S] = -1.0
            new = np.union1d(S, np.flatnonzero(t < 0))
            if S.size:
                r = np.linalg.solve(np.eye(S.size) - k * H[np.ix_(S, S)],
                                    -self.T0[S] + k * s_lin[S])
                keep = r > 0
                if not keep.all():
                    S = S[keep]
                    r = r[keep]
                    continue
            if new.size == S.size:
                break
            S = new
            r = np.linalg.solve(np.eye(S.size) - k * H[np.ix_(S, S)],
                                -self.T0[S] + k * s_lin[S])
        return u_lin + Gd[:, S] @ r

    def static_stiffness(self, x0: float, force: float) -> float:
        """Return the static point stiffness (N/m) at ``x0`` under ``force`` (slack included).

        The inverse of the line's elasticity at the contact point: what the simple
        catenary's k(x) stands for.
        """
        _, sl, N6, _ = self._element(x0)
        return force / float(N6 @ self.static_response(x0, force)[sl])
