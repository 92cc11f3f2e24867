"""Real-time catenary: modal reduction of a window of spans that moves with the train.

The finite-element line of :mod:`.fem` is periodic span by span, so a window of W spans
(both wires, droppers in tension, steady arms, messenger supports, anchored at the
window's ends) has the same modes wherever it sits. They are computed once (dense
generalised eigenproblem of the window's K and M, every mode up to ``modes_up_to`` Hz,
at least 40 Hz) and each mode is integrated by the same Newmark average-acceleration
rule as the full model, with Rayleigh modal damping zeta = alpha / (2 w) + beta w / 2.

Nonlinearity as in the full model: slack droppers (a correction force cancels a
dropper's linear force when it would push) and the contact are solved each tick as a
small active-set system, here in modal coordinates, so the whole tick is a few
vector operations on the retained modes.

When the train crosses into the next span and the window has to move, the state is
carried over by projection: the overlapping spans keep their displacement and velocity,
the span entering ahead starts from its static shape, and the modal coordinates of the
new window are q' = (M' Phi')^T E Phi q: E takes the nodal field of the spans both
windows hold to the new window's dofs, and (M' Phi')^T is the mass-orthogonal
projection onto the new window's modes (Phi'^T M' Phi' = I). On a line of one section
the operator is constant (periodicity) and precomputed.

A line of sections (``line.sections``, as for the FE line: the spans of each section
differ in length and dropper layout, at the same wires and tensions, see
``fem.SECTION_KEYS``; laid out by :class:`.window.SpanLayout` as the FE moving window
lays them out) is a sequence of spans, repeated as a whole when the line repeats. The
modes then depend on which spans the window holds: each window start over the
sequence (one period of it on an endless line) is a composition, and windows over the
same kinds of spans share one. Every distinct composition's window FE model, modes,
attachment modes, dropper rows and end dashpot rows are built at construction, one
shift operator per pair of consecutive starts, and ``prepare`` factorises each for the
step, so a tick never computes modes: a move between compositions applies its
operator and switches to the next window's arrays. The spans both windows hold are the
same spans, with the same mesh and static shape (a span's static shape depends on its
own supports and droppers only), so E is the same relabelling as in :mod:`.window`.
The cost is start-up time and memory, linear in the number of compositions (at most
one per span of the sequence): 6-9 s and 18-19 MiB each for the 6-span EN 50318
window (docs/en50318.md, section 6).

Errors of the reduction: on a finite line the window's fixed ends reflect the waves
that would run on into the line; ``behind`` and the number of spans ahead decide how
late the reflections come back (docs/en50318.md gives the comparison with the full
model). On an endless line (``line.repeat``) the window's ends are open, with the
wires' wave impedances sqrt(T rho) as dashpots on the end nodes (as in :mod:`.window`);
they couple the modes through a rank-4 damping, solved exactly each tick by the
Woodbury identity (a 4 x 4 system). Measured against a fixed FE line long enough that
nothing comes back, the window's remaining error (s -1.7 % after the 20 Hz filter) is
the reduction's, not the ends': the dashpots change it by less than 0.1 N. On a line of
sections against the FE moving window of the same sections
(bench/bench_modal_sections.py, sections of 2 and 3 spans of 60 m and 50 m) Fm is
within 0.1 % and s within 1 %.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.catenary.base import Catenary, LineGeometry, read_sections
from panto_ros.physics.catenary.fem import FemCatenary, active_set, one_blas_thread
from panto_ros.physics.catenary.fem_assembly import _check_sections
from panto_ros.physics.catenary.window import SpanLayout
from panto_ros.physics.params import ConfigError, ParamReader

MIN_BAND = 40.0  # Hz, the band the issue asks the real-time line to keep


def _dense(band: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n, n))
    for d in range(band.shape[0]):
        i = np.arange(n - d)
        out[i + d, i] = band[d, :n - d]
        out[i, i + d] = band[d, :n - d]
    return out


#: What one composition of the window (the spans it holds) has of its own: the window's
#: FE model, its modes and what the tick reads from them. The current one's are the
#: model's attributes of the same names (reassigned whole at a shift).
_PER_COMPOSITION = ('fe', 'Phi', 'omega', 'freq', 'n_modes', 'n_band', 'zeta', 'PhiD',
                    'PhiDT', 'U', 'cb', '_factors', 'dofs_per_span', 'per_span_droppers')


class ModalWindowCatenary(SpanLayout, Catenary):
    """Modal reduction of a W-span window of the FE line, moved span by span.

    ``line_kwargs`` are FemCatenary's keywords; ``sections``, (name, FemCatenary
    keywords) in track order, makes the line that sequence of sections, with one set
    of modes per distinct window composition (``n_compositions``), all built here.
    """

    SHALLOW_SNAPSHOT = True  # its state is reassigned at each step (tested)

    #: Several pantographs: the window starts ``behind`` spans behind the rearmost
    #: contact and reaches a span past the leading one; ``reset_multi`` grows a window
    #: that is too short (its modes computed again).
    multi_contact = True

    def __init__(self, line_kwargs: dict, *, spans: int = 5, behind: int = 2,
                 modes_up_to: float = 50.0, repeat: bool = False, name: str = '',
                 where: str = 'modal_window',
                 sections: list[tuple[str, dict]] | None = None):
        self.name = name
        self.repeat = bool(repeat)
        self._args = (dict(line_kwargs), behind, modes_up_to, where, sections)
        # The line's spans (fem.section_layout for a line of sections), as the FE
        # window lays them out.
        self._layout(line_kwargs, sections)
        n_line = self.n_line
        if spans < 3:
            raise ConfigError(f'{where}: window.spans = {spans} is too small (>= 3)')
        if not 1 <= behind <= spans - 2:
            # With no span behind, the contact sits on the window's anchored end right
            # after every move.
            raise ConfigError(f'{where}: window.behind = {behind} must be in 1..{spans - 2}')
        if modes_up_to < MIN_BAND:
            raise ConfigError(f'{where}: window.modes_up_to = {modes_up_to:g} Hz is below the '
                              f'{MIN_BAND:g} Hz the real-time line must keep')
        self.W = spans if self.repeat else min(spans, n_line)
        self.behind = behind
        self.modes_up_to = float(modes_up_to)
        kw = dict(line_kwargs)
        kw['n_spans'] = self.W
        kw['band'] = max(kw.get('band', 20.0), MIN_BAND)
        kw['evaluation_spans'] = None
        kw['name'] = name
        kw['where'] = where
        # On an endless line the window's ends are open: the wires' wave impedances as
        # dashpots on the end nodes (a rank-4 damping, Woodbury in modal coordinates).
        kw['open_ends'] = (True, True) if self.repeat else (False, False)
        self._window_eval = line_kwargs.get('evaluation_spans')
        self.span = float(line_kwargs['span'])
        self._compositions(kw)
        self.contact_stiffness = self.fe.contact_stiffness
        self.reset(0.0, 0.0)

    @classmethod
    def from_params(cls, p: ParamReader, name: str = '') -> 'ModalWindowCatenary':
        """Build from a config's ``parameters``: the FE line's keys plus ``window``.

        ``line.sections`` as for the FE line (:meth:`.fem.FemCatenary.from_params`):
        the sections may differ in their spans and dropper positions only.
        """
        w = p.section('window', {})
        spans = w.integer('spans', 5, minimum=3)
        behind = w.integer('behind', 2)
        up_to = w.number('modes_up_to', 50.0, positive=True)
        w.done()
        if p.has('line') and isinstance(p.data['line'], dict) and 'overlap' in p.data['line']:
            raise ConfigError(f'{p.where}: line.overlap: the modal window has one contact '
                              'wire and cannot model overlapping tension sections; use '
                              'model: fem (physics/catenary/overlap.py)')
        repeat, secs = read_sections(p)
        section_kw = total = None
        if secs is not None:
            section_kw = []
            for sec_name, sp in secs:
                section_kw.append((sec_name, FemCatenary.read_params(sp, name)))
                sp.done()
            total = math.inf if repeat else sum(k['n_spans'] for _, k in section_kw)
        kw = FemCatenary.read_params(p, name, total)
        if section_kw is not None:
            _check_sections(kw, section_kw)
        return cls(kw, spans=spans, behind=behind, modes_up_to=up_to, repeat=repeat,
                   name=name, where=p.where, sections=section_kw)

    # ------------------------------------------------------------------ compositions
    def _starts(self) -> range:
        """Window starts that give every composition: one period, or the finite line's."""
        return range(self.n_unit) if self.repeat else range(self.n_line - self.W + 1)

    def _compositions(self, kw: dict) -> None:
        """Build every distinct window's modes and the shift operator of each move.

        A window start k holds spans k..k+W-1; windows over the same kinds of spans
        share one set of modes. All of it is built here, before any tick.
        """
        self._comps: dict[tuple, dict] = {}
        self._keys = []
        for k in self._starts():
            key, layout = self.window_layout(k, self.W)
            self._keys.append(key)
            if key not in self._comps:
                ckw = dict(kw, layout=layout) if self.sections else kw
                c = self._modes(FemCatenary(**ckw))
                c['key'] = key
                self._comps[key] = c
        # Window shift by one span, from start k to k + 1: q' = (M' Phi')^T E Phi q,
        # E taking the nodal dofs of the spans both hold (the same spans, so the same
        # mesh and static shape) to the new window's; the span entering starts from its
        # static shape (zero displacement from it).
        self._ops: dict[tuple, np.ndarray] = {}
        n_keys = len(self._keys)
        pairs = [(self._keys[k], self._keys[(k + 1) % n_keys]) for k in range(n_keys)
                 if self.repeat or k + 1 < n_keys]
        for a_key, b_key in pairs:
            if (a_key, b_key) in self._ops:
                continue
            a, b = self._comps[a_key], self._comps[b_key]
            n = a['Phi'].shape[0]
            shift = a['dofs_per_span']
            self._ops[a_key, b_key] = b['MPhi'][:n - shift].T @ a['Phi'][shift:]
        for c in self._comps.values():
            del c['MPhi']                      # only the operators needed it
        self._use(self._comps[self._keys[0]])

    def _key_at(self, k: int) -> tuple:
        return self._keys[k % len(self._keys)] if self.repeat else self._keys[k]

    def _use(self, c: dict) -> None:
        """Make composition ``c`` the window's (its modes, FE model and factors)."""
        for name in _PER_COMPOSITION:
            setattr(self, name, c[name])
        self._key = c['key']

    @property
    def n_compositions(self) -> int:
        """Number of distinct windows (sets of modes) the line needs."""
        return len(self._comps)

    def _x0(self, k: int) -> float:
        """Track position of span ``k``'s first support."""
        return self.span_start(k) if self.sections else k * self.span

    def _span_of(self, x: float) -> int:
        return self.span_index(x) if self.sections else int(x // self.span)

    # ------------------------------------------------------------------ modes
    def _modes(self, fe: FemCatenary) -> dict:
        from scipy.linalg import eigh
        n = fe.ndof
        free = np.setdiff1d(np.arange(n), fe.fixed)
        K = _dense(np.asarray(fe.Kb), n)[np.ix_(free, free)]
        M = _dense(np.asarray(fe.Mb), n)[np.ix_(free, free)]
        wmax = 2 * np.pi * self.modes_up_to
        with one_blas_thread():
            w2, V = eigh(K, M, subset_by_value=(-1.0, wmax ** 2), driver='gvx')
            # Attachment modes: the static response to each dropper's force pair, made
            # M-orthogonal to the modes. A truncated modal basis of the line with
            # droppers in tension cannot represent a slack dropper (that shape lives in
            # the stiff dropper-stretch modes far above the band); these can.
            nd = fe.n_droppers
            D = np.zeros((n, nd))
            D[fe.d_c, np.arange(nd)] = 1.0
            D[fe.d_m, np.arange(nd)] = -1.0
            att = np.linalg.solve(K, D[free])
            att -= V @ (V.T @ (M @ att))
            basis = np.hstack([V, att])
            kr = basis.T @ K @ basis
            mr = basis.T @ M @ basis
            w2, X = eigh(kr, mr)
            V = basis @ X
        c = {'fe': fe, '_factors': {}}
        c['n_band'] = int(np.count_nonzero(w2 <= wmax ** 2))
        Phi = np.zeros((n, w2.size))
        Phi[free] = V                          # mass-normalised: Phi^T M Phi = I
        c['omega'] = omega = np.sqrt(np.clip(w2, 0.0, None))
        c['freq'] = omega / (2 * np.pi)
        c['n_modes'] = w2.size
        c['Phi'] = Phi
        c['zeta'] = fe.alpha / (2 * omega) + fe.beta * omega / 2
        c['PhiD'] = PhiD = Phi[fe.d_c] - Phi[fe.d_m]  # droppers x modes
        c['PhiDT'] = np.ascontiguousarray(PhiD.T)
        MPhi = np.zeros((n, w2.size))
        MPhi[free] = M @ V
        c['MPhi'] = MPhi
        # The dofs of the window's first span (4 per node, up to its second support).
        c['dofs_per_span'] = 4 * int(fe.support_nodes[1] - fe.support_nodes[0])
        c['per_span_droppers'] = int(np.count_nonzero(fe.dropper_x < fe.support_x[1]))
        # End dashpots: U = Phi at the wires' end dofs (4 x modes), C_b their impedances.
        c['U'] = c['cb'] = None
        if any(fe.open_ends):
            last = 4 * (fe.nn - 1)
            ends = np.array([0, 2, last, last + 2])
            zc = np.sqrt(fe.cw['tension'] * fe.cw['mass'])
            zm = np.sqrt(fe.mw['tension'] * fe.mw['mass'])
            c['U'] = np.ascontiguousarray(Phi[ends])
            c['cb'] = np.array([zc, zm, zc, zm])
        return c

    def _factor(self, dt: float):
        f = self._factors.get(dt)
        if f is None:
            if not dt > 0:
                raise ValueError(f'time step must be > 0, got {dt!r}')
            c = 2 * self.zeta * self.omega
            A = self.omega ** 2 + 4.0 / dt ** 2 + (2.0 / dt) * c
            inv = 1.0 / A
            H = (self.PhiD * inv) @ self.PhiD.T
            # q_lin = b1 q + b2 q' + inv q'' (Newmark predictor, modal damping c).
            b1 = (4.0 / dt ** 2 + (2.0 / dt) * c) * inv
            b2 = (4.0 / dt + c) * inv
            wood = None
            if self.U is not None:
                # A = D + U^T B U with B = (2/dt) C_b: A^-1 x = D^-1 x - DU S^-1 U D^-1 x,
                # S = B^-1 + U D^-1 U^T (Woodbury; 4 x 4).
                U = self.U
                DU = np.ascontiguousarray((U * inv).T)            # modes x 4
                S = np.diag(1.0 / ((2.0 / dt) * self.cb)) + U @ DU
                Sinv = np.linalg.inv(S)
                DUS = DU @ Sinv                                  # modes x 4
                H = H - (self.PhiD @ DUS) @ (self.PhiD @ DU).T
                wood = (DU, DUS)
            f = (inv, b1, b2, H, wood)
            self._factors[dt] = f
        return f

    def _apply_inverse_correction(self, x: np.ndarray, wood) -> np.ndarray:
        """Turn D^-1 b (in ``x``) into A^-1 b in place (the end dashpots' share)."""
        DU, DUS = wood
        x -= DUS @ (self.U @ x)
        return x

    # ------------------------------------------------------------------ interface
    @property
    def length(self) -> float:
        """Length of the line (m); infinite when the spans repeat."""
        if self.repeat:
            return math.inf
        return self.unit_length if self.sections else self.span * self.n_line

    @property
    def period(self) -> float:
        """Length of the repeated part (one span, or the sequence of sections, m)."""
        return self.unit_length if self.sections else self.span

    def prepare(self, dt: float) -> None:
        """Build the step's factors for ``dt`` of every composition now.

        So that no tick computes any: a shift between compositions then only applies
        a precomputed operator and switches to the next window's arrays.
        """
        key = self._key
        for c in self._comps.values():
            self._use(c)
            self._factor(dt)
        self._use(self._comps[key])

    def geometry(self) -> LineGeometry:
        """Supports and droppers of the whole line, or one section of an endless one."""
        if self.sections:
            return self.sections_geometry(self.fe.nominal_height)
        n = 1 if self.repeat else self.n_line
        supports = [i * self.span for i in range(n + 1)]
        droppers = [i * self.span + p for i in range(n)
                    for p in self.fe.dropper_pos.tolist()]
        return LineGeometry(supports=supports, droppers=droppers, length=n * self.span,
                            nominal_height=self.fe.nominal_height,
                            period=self.span if self.repeat else None)

    def evaluation_window(self):
        """Track positions [first, last) of the evaluated spans."""
        if self._window_eval is None:
            return None
        a, b = self._window_eval
        if self.sections:
            return self.span_start(a), (math.inf if self.repeat else self.span_start(b))
        if self.repeat:  # endless: from the first evaluated span on
            return a * self.span, math.inf
        return a * self.span, b * self.span

    def _window_start(self, x: float) -> int:
        k = self._span_of(x)
        if self.repeat:
            return max(k - self.behind, 0)
        return min(max(k - self.behind, 0), self.n_line - self.W)

    def _row(self, x: float):
        """Mode-shape row and slope row of the contact wire at line position ``x``."""
        if not 0.0 <= x <= self.length + 1e-9:
            raise ValueError(f'contact point {x:g} m is outside the line [0, {self.length:g}]')
        _, sl, N6, dN6 = self.fe._element(x - self.offset)
        rows = self.Phi[sl]                     # contiguous 6 x modes
        z0 = self.fe.z0[sl]
        return N6 @ rows, dN6 @ rows, float(N6 @ z0), float(dN6 @ z0)

    def reset(self, x0: float, static_force: float) -> None:
        """Put the line in static equilibrium under ``static_force`` at ``x0``, at rest."""
        self.k0 = self._window_start(x0)
        if self._key_at(self.k0) != self._key:
            self._use(self._comps[self._key_at(self.k0)])
        self.offset = self._x0(self.k0)
        self.pos = float(x0)
        self._multi = None
        n = self.n_modes
        self.q = np.zeros(n)
        if static_force:
            u = self.fe.static_response(x0 - self.offset, static_force)
            # Static modal coordinates: q = Omega^-2 Phi^T f with f = K u.
            self.q = (self.Phi.T @ (blas_sbmv(self.fe.Kb, u))) / self.omega ** 2
        self.qd = np.zeros(n)
        self.qdd = np.zeros(n)
        self.slack = np.zeros(0, dtype=int)
        self.last_force = float(static_force)
        self.shifts = 0
        self._x2 = np.empty((2, n))
        phi, dphi, z0, dz0 = self._row(self.pos)
        self._wz = z0 + float(phi @ self.q)
        self._wv = 0.0

    def wire(self) -> tuple[float, float]:
        """Contact-wire height (m) and its rate along the moving contact point (m/s)."""
        return self._wz, self._wv

    def _shift(self, k_new: int) -> None:
        while self.k0 < k_new:
            key = self._key_at(self.k0 + 1)
            op = self._ops[self._key, key]
            state = op @ np.column_stack([self.q, self.qd, self.qdd])
            self.q, self.qd, self.qdd = (np.ascontiguousarray(state[:, i]) for i in range(3))
            if key != self._key:
                self._use(self._comps[key])
                self._x2 = np.empty((2, self.n_modes))
            self.k0 += 1
            self.shifts += 1
        self.offset = self._x0(self.k0)
        self.slack = np.zeros(0, dtype=int)

    def step(self, dt: float, x_next: float, force: float) -> None:
        """Advance by ``dt`` with the contact point moving to ``x_next`` under ``force``."""
        k_new = self._window_start(x_next)
        if k_new != self.k0:
            if k_new < self.k0:
                raise ValueError('the modal window only moves forward along the line')
            self._shift(k_new)
        inv, b1, b2, H, wood = self._factor(dt)
        q, qd, qdd = self.q, self.qd, self.qdd
        q_lin = b1 * q
        q_lin += b2 * qd
        q_lin += inv * qdd
        phi, dphi, z0, dz0 = self._row(x_next)
        gc = phi * inv
        if wood is not None:
            # Right-hand side share of the dashpots U^T C_b U (2/dt q + q'), then A^-1.
            q_lin += wood[0] @ (self.cb * (self.U @ ((2.0 / dt) * q + qd)))
            self._apply_inverse_correction(q_lin, wood)
            self._apply_inverse_correction(gc, wood)
        ngc = float(phi @ gc)
        X = self._x2
        X[0] = q_lin
        X[1] = gc
        Y = X @ self.PhiDT                      # dropper stretch of q_lin and of gc
        s_lin, dgc = Y[0], Y[1]
        w_free = z0 + float(phi @ q_lin)
        ke = self.fe.k_dropper
        t0 = self.fe.T0
        F = float(force)
        if self.slack.size == 0 and (t0 - ke * (s_lin + dgc * F)).min() >= 0.0:
            S = self.slack
            q_new = q_lin + gc * F
        else:
            S, r, F = active_set(self.slack, t0, ke, s_lin, dgc, H, ngc, w_free,
                                 self.contact_stiffness, None, F)
            q_new = q_lin + gc * F
            self._slack_correction(q_new, S, r, inv, wood)
        self.slack = S
        self._accept(q_new, dt)
        speed = (x_next - self.pos) / dt
        self.pos = float(x_next)
        self.last_force = F
        self._wz = z0 + float(phi @ q_new)
        self._wv = float(phi @ self.qd) + speed * (dz0 + float(dphi @ q_new))

    def steps_ahead(self, dt: float, xs, forces) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the wire (heights, rates) after steps to ``xs[k]`` under ``forces[k]``.

        What ``len(xs)`` calls of :meth:`step` would return (to round-off: 1e-15
        relative), with the line's own state left as it is: the rig bridge's shadow
        line predicts over the actuator's delay with it each sample, where the steps in
        Python cost 70 us each (issue 22). One compiled loop (kernels.modal_steps) per
        window position, the shifts between as :meth:`_shift` makes them. None where
        the loop does not apply (no numba, open ends, several contact points, a step
        size not prepared by :meth:`prepare_steps`); the caller then steps a copy.
        """
        out = self._compiled_steps(dt, xs, forces)
        return None if out is None else out[:2]

    def step_compiled(self, dt: float, x_next: float, force: float) -> bool:
        """Take :meth:`step` through the compiled loop; False (nothing done) where it cannot.

        The same step to round-off; for the rig bridge's shadow line (the catenary node
        keeps :meth:`step`).
        """
        out = self._compiled_steps(dt, (float(x_next),), (float(force),))
        if out is None:
            return False
        zs, vs, q, qd, qdd, slack, k0, key = out
        if key != self._key:
            self._use(self._comps[key])
            self._x2 = np.empty((2, self.n_modes))
        if k0 != self.k0:
            self.shifts += k0 - self.k0
            self.k0 = k0
            self.offset = self._x0(k0)
        self.q, self.qd, self.qdd, self.slack = q, qd, qdd, slack
        self.pos = float(x_next)
        self.last_force = float(force)
        self._wz, self._wv = float(zs[0]), float(vs[0])
        return True

    def prepare_steps(self, dt: float) -> bool:
        """Make :meth:`steps_ahead` and :meth:`step_compiled` ready for ``dt``; whether they run.

        Compiles the loop (or loads it from numba's cache) and builds, for each window
        composition, the step's factors and the droppers' stretch per unit load at each
        dof (1.2 MB and about 30 ms for the EN 50318 window), so that no step does.
        """
        from panto_ros.physics.catenary import fem, kernels
        if self.U is not None or not fem._kernels():
            return False
        kernels.warm_up()
        self.prepare(dt)
        with one_blas_thread():
            for c in self._comps.values():
                steps = c.setdefault('_steps', {})
                if dt not in steps:
                    inv, b1, b2, H, _ = c['_factors'][dt]
                    fe = c['fe']
                    G = np.ascontiguousarray((c['Phi'] * inv) @ c['PhiD'].T)
                    steps[dt] = (fe.x, c['Phi'], fe.z0, inv, b1, b2, c['PhiD'], G, H, fe.T0,
                                 fe.k_dropper)
        self._steps_ready = True
        return True

    def _compiled_steps(self, dt: float, xs, forces):
        """Return the steps of :meth:`steps_ahead`: wire, end state, window start and key."""
        from panto_ros.physics.catenary.kernels import modal_steps as run
        if self._multi is not None or not getattr(self, '_steps_ready', False):
            return None
        n = len(xs)
        k0, key, pos = self.k0, self._key, self.pos
        if not n:
            return np.empty(0), np.empty(0), self.q, self.qd, self.qdd, self.slack, k0, key
        if not 0.0 <= xs[0] <= xs[-1] <= self.length + 1e-9:
            raise ValueError(f'contact point {xs[-1]:g} m is outside the line '
                             f'[0, {self.length:g}]')
        xs = np.asarray(xs, dtype=float)
        forces = np.asarray(forces, dtype=float)
        q, qd, qdd, slack = self.q, self.qd, self.qdd, self.slack
        last = self._window_start(xs[-1])
        if last == k0:   # no shift: one run (nearly every sample)
            pack = self._comps[key].get('_steps', {}).get(dt)
            if pack is None:
                return None   # not prepared (prepare_steps)
            q, qd, qdd, slack, zs, vs, ok = run(q, qd, qdd, slack, xs, self.offset, pos,
                                                forces, dt, *pack)
            return (zs, vs, q, qd, qdd, slack, k0, key) if ok else None
        starts = [self._window_start(x) for x in xs.tolist()]
        zs, vs = np.empty(n), np.empty(n)
        i = 0
        while i < n:
            if starts[i] != k0:
                if starts[i] < k0:
                    raise ValueError('the modal window only moves forward along the line')
                while k0 < starts[i]:
                    nkey = self._key_at(k0 + 1)
                    state = self._ops[key, nkey] @ np.column_stack([q, qd, qdd])
                    q, qd, qdd = (np.ascontiguousarray(state[:, j]) for j in range(3))
                    key, k0 = nkey, k0 + 1
                slack = np.zeros(0, dtype=np.int64)
            j = i + 1
            while j < n and starts[j] == k0:
                j += 1
            pack = self._comps[key].get('_steps', {}).get(dt)
            if pack is None:
                return None
            q, qd, qdd, slack, zs[i:j], vs[i:j], ok = run(
                q, qd, qdd, slack, xs[i:j], self._x0(k0), pos, forces[i:j], dt, *pack)
            if not ok:
                return None   # an active set that did not settle: step() says so
            pos = xs[j - 1]
            i = j
        return zs, vs, q, qd, qdd, slack, k0, key

    def _slack_correction(self, q_new: np.ndarray, S: np.ndarray, r: np.ndarray, inv,
                          wood) -> None:
        """Add to ``q_new``, in place, the modal response to the slack droppers ``S``.

        ``r`` are the correction forces that cancel their linear force (active_set),
        applied through the step's inverse (the end dashpots' share by Woodbury).
        """
        if S.size:
            corr = (r @ self.PhiD[S]) * inv
            if wood is not None:
                self._apply_inverse_correction(corr, wood)
            q_new += corr

    def _accept(self, q_new: np.ndarray, dt: float) -> None:
        """Take the step's displacement: Newmark (average acceleration) rates from it."""
        q, qd, qdd = self.q, self.qd, self.qdd
        dq = q_new - q
        qdd_new = (4.0 / dt ** 2) * dq
        qdd_new -= (4.0 / dt) * qd
        qdd_new -= qdd
        qd_new = (2.0 / dt) * dq
        qd_new -= qd
        self.qd = qd_new
        self.qdd = qdd_new
        self.q = q_new

    # ------------------------------------------------------------------ several contacts
    def _spans_needed(self, xs) -> int:
        """Spans from ``behind`` the rearmost contact to one past the leading one.

        The contacts' span indices differ by up to floor(spread / span) + 1 as they
        move, so the window is sized for the most.
        """
        spread = max(xs) - min(xs)
        span = self.min_span if self.sections else self.span
        return int(spread // span) + 1 + self.behind + 2

    def _check_reach(self, xs) -> None:
        k_lead = self._span_of(max(xs))
        last = self.k0 + self.W - 1
        if not self.repeat and last == self.n_line - 1:
            last += 1  # the line's own end is the window's: no span needed beyond it
        if k_lead >= last:
            spans = (f'{self.span:g} m' if not self.sections else
                     f'{self.min_span:g}-{max(L for L, _ in self.unit):g} m')
            raise ValueError(
                f'the modal window ({self.W} spans of {spans}, {self.behind} behind '
                f'the rearmost contact) does not reach a span past the leading contact '
                f'{max(xs) - min(xs):g} m ahead: it needs window.spans >= '
                f'{self._spans_needed(xs)}')

    def reset_multi(self, xs, static_forces) -> None:
        """Put the line in static equilibrium under ``static_forces[i]`` (N) at ``xs[i]`` (m)."""
        xs = [float(x) for x in xs]
        if len(xs) == 1:
            self.reset(xs[0], float(static_forces[0]))
            self._multi = None
            return
        need = self._spans_needed(xs)
        if need > self.W and (self.repeat or need <= self.n_line):
            # Grow the window to hold every contact point (the modes are computed again:
            # seconds per composition, once, before the run).
            kw, behind, up_to, where, sections = self._args
            self.__init__(kw, spans=need, behind=behind, modes_up_to=up_to,
                          repeat=self.repeat, name=self.name, where=where,
                          sections=sections)
        self.reset(min(xs), 0.0)
        self._check_reach(xs)
        fe = self.fe
        b = np.zeros(fe.ndof)
        for x, f in zip(xs, static_forces):
            _, sl, N6, _ = fe._element(x - self.offset)
            b[sl] += N6 * float(f)
        if np.any(b):
            u = fe._static_solve(b)
            self.q = (self.Phi.T @ (blas_sbmv(fe.Kb, u))) / self.omega ** 2
        # Reassigned whole at every step, never changed in place (a shallow copy of the
        # model's attributes is a snapshot: the rig bridge's shadow line relies on it).
        self._multi = {'pos': xs, 'forces': [float(f) for f in static_forces],
                       'wires': [self._wire_at(x, 0.0, self.q, self.qd) for x in xs]}

    def _wire_at(self, x: float, speed: float, q, qd) -> tuple[float, float]:
        phi, dphi, z0, dz0 = self._row(x)
        return (z0 + float(phi @ q), float(phi @ qd) + speed * (dz0 + float(dphi @ q)))

    def wires(self) -> list[tuple[float, float]]:
        """Wire height and rate at every contact point, in the order of ``reset_multi``."""
        return [self.wire()] if self._multi is None else list(self._multi['wires'])

    def step_multi(self, dt: float, xs, forces) -> None:
        """Advance by ``dt`` while contact point i moves to ``xs[i]`` under ``forces[i]``.

        The same implicit step as :meth:`step` with the contact forces prescribed at
        every point: their modal loads add, and the slack droppers' active set sees
        their summed stretch.
        """
        multi = self._multi
        if multi is None:
            if len(xs) != 1:
                raise ValueError('step_multi() needs reset_multi() with as many contact '
                                 'points')
            self.step(dt, float(xs[0]), float(forces[0]))
            return
        xs = [float(x) for x in xs]
        if len(xs) != len(multi['pos']):
            raise ValueError('step_multi() needs reset_multi() with as many contact points')
        k_new = self._window_start(min(xs))
        if k_new != self.k0:
            if k_new < self.k0:
                raise ValueError('the modal window only moves forward along the line')
            self._shift(k_new)
        self._check_reach(xs)
        inv, b1, b2, H, wood = self._factor(dt)
        q, qd, qdd = self.q, self.qd, self.qdd
        q_lin = b1 * q
        q_lin += b2 * qd
        q_lin += inv * qdd
        if wood is not None:
            q_lin += wood[0] @ (self.cb * (self.U @ ((2.0 / dt) * q + qd)))
            self._apply_inverse_correction(q_lin, wood)
        g = np.zeros_like(q)
        Fs = [float(f) for f in forces]
        for x, f in zip(xs, Fs):
            phi = self._row(x)[0]
            g += phi * (inv * f)
        if wood is not None:
            self._apply_inverse_correction(g, wood)
        s_lin = q_lin @ self.PhiDT
        dg = g @ self.PhiDT                     # dropper stretch of all the loads
        ke = self.fe.k_dropper
        t0 = self.fe.T0
        q_new = q_lin + g
        if self.slack.size == 0 and (t0 - ke * (s_lin + dg)).min() >= 0.0:
            S = self.slack
        else:
            S, r, _ = active_set(self.slack, t0, ke, s_lin, dg, H, 0.0, 0.0,
                                 self.contact_stiffness, None, 1.0)
            self._slack_correction(q_new, S, r, inv, wood)
        self.slack = S
        self._accept(q_new, dt)
        wires = [self._wire_at(x, (x - x_old) / dt, q_new, self.qd)
                 for x, x_old in zip(xs, multi['pos'])]
        self._multi = {'pos': xs, 'forces': Fs, 'wires': wires}
        self.pos = xs[0]
        self.last_force = Fs[0]
        self._wz, self._wv = wires[0]


def blas_sbmv(band: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Symmetric banded (lower storage) matrix times vector."""
    from scipy.linalg import blas
    return blas.dsbmv(band.shape[0] - 1, 1.0, band, x, lower=1)
