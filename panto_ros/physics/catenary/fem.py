"""Stepping the FE line: Newmark on the banded matrix, slack droppers, moving contact.

Newmark average acceleration on the banded matrix of :class:`.fem_assembly.FemLine`,
factorised once per step size; slack droppers and the contact are an active-set
correction with precomputed responses. Coupling: ``step`` (the partitioned HIL
interface, ``coupling: force | head``) or ``coupled_step`` (with a linear pantograph,
monolithic). The predictor and Newmark update take the compiled kernels (:mod:`.kernels`)
when numba is there. docs/en50318.md gives the solver and its figures; :mod:`.window`
runs this line over any length, :mod:`.overlap` joins tension sections.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas, lapack

from panto_ros.physics.catenary import kernels
from panto_ros.physics.catenary.base import Catenary
from panto_ros.physics.catenary.fem_assembly import KD, FemLine, section_layout
from panto_ros.physics.params import ConfigError, ParamReader

daxpy = blas.daxpy
_W4 = np.array([0, 1, 4, 5])  # the contact wire's Hermite dofs in a 6-dof slice
try:  # scipy's CSR product kernel; the public `@` adds ~10 us of dispatch per call
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - other scipy layouts
    _csr_matvec = None
# A contact-dof response A^-1 e_k decays by about 10x per 0.5 m element away from k
# (the wire's inertia over one step dominates A); it is computed on a window around
# k wide enough that what is cut off is below this fraction of its peak, i.e. far
# below double rounding.
RESPONSE_CUTOFF = 1e-30
#: The predictor and Newmark update through the compiled kernels (kernels.py) when numba
#: is there; False takes LAPACK and numpy (the same results up to round-off). Set False
#: by the first factor when numba fails to import.
USE_KERNELS = kernels.AVAILABLE


def _kernels() -> bool:
    """Load the kernels if ``USE_KERNELS``; whether the step takes them."""
    global USE_KERNELS
    if USE_KERNELS and not kernels.load():
        USE_KERNELS = False
    return USE_KERNELS


def one_blas_thread():
    """Return a context limiting BLAS to one thread (threadpoolctl when installed).

    The per-step work is many small banded solves; on the 2-core target a second BLAS
    thread makes them several times slower.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional dependency: fall back to the environment's setting
        import contextlib
        return contextlib.nullcontext()
    return threadpool_limits(1)


def _newmark_factor(cat: 'FemCatenary', a0: float, a1: float) -> np.ndarray:
    """Return the Cholesky factor (upper band storage) of A = K + a0 M + a1 C."""
    al, be = cat.alpha, cat.beta
    # A = K + a0 M + a1 (alpha M + beta K)
    ab = (1.0 + a1 * be) * cat.Kb + (a0 + a1 * al) * cat.Mb
    for sl, c in cat.cx_parts:
        ab[0, sl] += a1 * c
    ab[0, cat.fixed] = 1.0
    # Upper band storage: LAPACK's two triangular sweeps (U^T then U) are about 20 %
    # faster than with the lower factor on this band (the L^T sweep is the slow one).
    chol, info = lapack.dpbtrf(_lower_to_upper(ab), lower=0)
    if info != 0:
        raise ValueError(f'Newmark matrix not positive definite (info {info})')
    return np.asfortranarray(chol)


class _Factor:
    """Everything that depends on the step size: the factorised A and the responses."""

    def __init__(self, cat: 'FemCatenary', dt: float):
        self.dt = dt
        a0 = 4.0 / dt ** 2
        a1 = 2.0 / dt
        al, be = cat.alpha, cat.beta
        self.chol = _newmark_factor(cat, a0, a1)
        # Right-hand side: M y1 + K y2 with y1 = (a0 + a1 al) u + (4/dt + al) v + a,
        # y2 = be (a1 u + v).
        self.cu_m = a0 + a1 * al
        self.cv_m = 4.0 / dt + al
        self.cu_k = be * a1
        self.cv_k = be
        self.ck = 1.0 + a1 * be
        self.cm_ck = (a0 + a1 * al) / self.ck
        # u_lin = A^-1 M (p_u u + p_v v + a) + q_u u + q_v v
        self.p_u = self.cu_m - self.cm_ck * self.cu_k
        self.p_v = self.cv_m - self.cm_ck * self.cv_k
        self.q_u = self.cu_k / self.ck
        self.q_v = self.cv_k / self.ck
        # The open ends' diagonal damping D adds D (a1 u + v) / ck to the predictor's
        # right-hand side (the share of it that K y2 / ck does not already hold).
        self.cx_parts = [(sl, c / self.ck) for sl, c in cat.cx_parts]
        self.a1 = a1
        if _kernels():  # the kernels' form of the same (kernels.predict)
            self.cx_full = np.zeros(cat.ndof)
            for sl, c in self.cx_parts:
                self.cx_full[sl] += c
            self.fwd, self.bwd, self.rdiag = kernels.scaled_factor(self.chol)
        self._dropper_responses(cat)
        self.k_eff = cat.k_dropper * (1.0 + a1 * be)
        self.blocks: dict[int, tuple] = {}
        self.reach = self._response_reach(cat)

    def _dropper_responses(self, cat: 'FemCatenary') -> None:
        """Solve the droppers' responses, their reach and their mutual flexibility H."""
        nd = cat.n_droppers
        D = np.zeros((cat.ndof, nd))
        D[cat.d_c, np.arange(nd)] = 1.0
        D[cat.d_m, np.arange(nd)] = -1.0
        Gd = self.solve(D)
        self.GdT = np.ascontiguousarray(Gd.T)   # droppers x dofs: rows gather fast
        # Each dropper's response decays along the line like a contact response: the
        # dofs where it exceeds RESPONSE_CUTOFF of its peak, (first, end) per dropper,
        # are all a slack dropper's correction needs to touch.
        big = np.abs(self.GdT) > RESPONSE_CUTOFF * np.abs(self.GdT).max(axis=1, keepdims=True)
        first = big.argmax(axis=1)
        end = cat.ndof - big[:, ::-1].argmax(axis=1)
        self.gd_span = list(zip(first.tolist(), end.tolist()))
        self.H = Gd[cat.d_c, :] - Gd[cat.d_m, :]

    def solve(self, b: np.ndarray) -> np.ndarray:
        x, info = lapack.dpbtrs(self.chol, b, lower=0)
        if info != 0:
            raise ValueError(f'banded solve failed (info {info})')
        return x

    def _response_reach(self, cat: 'FemCatenary') -> int:
        """Return the half-width (dofs) of the window the contact responses need.

        Full responses A^-1 e_k of the contact-wire dofs of the nodes of one middle span
        give the farthest dof at which |A^-1 e_k| exceeds RESPONSE_CUTOFF of its peak;
        the window adds one node's dofs on either side for margin.
        """
        n = cat.ndof
        s = cat.n_spans // 2
        nodes = np.flatnonzero((cat.x >= cat.support_x[s]) & (cat.x <= cat.support_x[s + 1]))
        ks = np.concatenate([4 * nodes, 4 * nodes + 1])
        E = np.zeros((n, ks.size))
        E[ks, np.arange(ks.size)] = 1.0
        R = np.abs(self.solve(E))
        reach = 0
        for j, k in enumerate(ks):
            big = np.flatnonzero(R[:, j] > RESPONSE_CUTOFF * R[:, j].max())
            reach = max(reach, k - big[0], big[-1] - k)
        return int(reach + 2 * KD)

    def element_block(self, cat: 'FemCatenary', e: int):
        """Responses A^-1 e_k of element ``e``'s contact-wire dofs, cached.

        Returns (lo, hi, the 4 responses on dofs lo:hi (4 x (hi - lo)), the droppers'
        responses at those dofs (4 x droppers), their 4 x 4 flexibility). The responses
        are solved on the window lo:hi = 4e -/+ reach only (the triangular sweeps of
        the band factor restricted to it), as they vanish outside to far below rounding.
        The contact point crosses an element in several steps.
        """
        out = self.blocks.get(e)
        if out is not None:
            return out
        if cat.block_limit and len(self.blocks) >= cat.block_limit:
            self.blocks.pop(next(iter(self.blocks)))     # the oldest: passed long ago
        n = cat.ndof
        idx = (4 * e, 4 * e + 1, 4 * e + 4, 4 * e + 5)
        lo = max(0, 4 * e - self.reach)
        hi = min(n, 4 * e + 6 + self.reach)
        E = np.zeros((hi - lo, 4), order='F')
        for j, k in enumerate(idx):
            if k not in cat.fixed_set:
                E[k - lo, j] = 1.0
        # Upper band storage: column j holds rows j - KD .. j, so the slice lo:hi is the
        # factor's principal block (LAPACK ignores the entries above row lo).
        x, info = lapack.dpbtrs(self.chol[:, lo:hi], E, lower=0, overwrite_b=1)
        if info != 0:
            raise ValueError(f'banded solve failed (info {info})')
        blk = np.ascontiguousarray(x.T)
        rows = list(idx)
        rl = [k - lo for k in idx]
        res = (lo, hi, blk, np.ascontiguousarray(self.GdT[:, rows].T),
               np.ascontiguousarray(blk[:, rl]))
        self.blocks[e] = res
        return res


def _lower_to_upper(ab: np.ndarray) -> np.ndarray:
    """Return the upper band storage of a symmetric band given in lower storage."""
    kd, n = ab.shape[0] - 1, ab.shape[1]
    up = np.zeros_like(ab)
    for d in range(kd + 1):
        up[kd - d, d:] = ab[d, :n - d]
    return np.asfortranarray(up)



class FemCatenary(FemLine, Catenary):
    """Contact and messenger wires as tensioned beams with tension-only droppers."""

    multi_contact = True

    def __init__(self, **line):
        """Build the line (:class:`.fem_assembly.FemLine`'s keywords) at rest, x = 0."""
        super().__init__(**line)
        self._factors: dict[float, _Factor] = {}
        # Cached contact responses kept per factor (0: all, as a moving window keeps
        # those of the spans its contact points keep crossing).
        self.block_limit = 64
        self._ell = None   # M row by row for the kernels (kernels.ell_rows), when used
        self.reset(0.0, 0.0)

    @classmethod
    def from_params(cls, p: ParamReader, name: str = '', deviation=None):
        """Build from a config's ``parameters`` mapping.

        With ``line: {sections: [...]}`` the line is a sequence of sections that differ
        in their spans (``spans``: number and length; ``droppers.positions``); the
        wires, their tensions and everything else are the line's (see ``SECTION_KEYS``).
        A line with ``line: {repeat: true}`` or ``window: {moving: true}`` is a
        :class:`.window.MovingWindowFem`, which the loader (:mod:`panto_ros.config`)
        builds from the same parameters (:meth:`read_line`); here it is an error.
        """
        if p.has('line') and isinstance(p.data['line'], dict) and 'overlap' in p.data['line']:
            # Tension sections joined by overlaps (two contact wires): overlap.py.
            if deviation is not None:
                raise ConfigError(f'{p.where}: a geometry deviation ({deviation.where}) is '
                                  'not applied to a line with overlaps (line.overlap) yet: '
                                  'use a line of one tension section')
            from panto_ros.physics.catenary.overlap import OverlapLine
            return OverlapLine.from_params(p, name)
        kw, section_kw, window, repeat = cls.read_line(p, name)
        if repeat or window.get('moving'):
            raise ConfigError(f'{p.where}: a moving window line (line.repeat or '
                              'window.moving) is built by window.MovingWindowFem, not '
                              'FemCatenary')
        if section_kw is None:
            return cls(**kw, deviation=deviation)
        layout, info = section_layout(section_kw)
        return cls(**kw, layout=layout, sections=info, deviation=deviation)

    def as_built(self, deviation, where: str = 'fem') -> 'FemCatenary':
        """Return this line as built, at rest (:meth:`.fem_assembly.FemLine.as_built`).

        The copy shares this line's Newmark factors and contact responses (one dict).
        """
        out = super().as_built(deviation, where)
        out.reset(0.0, 0.0)
        return out

    # ------------------------------------------------------------------ stepping
    def prepare(self, dt: float, elements=()) -> None:
        """Factorise for ``dt`` and solve the contact responses of ``elements`` now."""
        fac = self.factor(dt)
        for e in elements:
            fac.element_block(self, e)
        if _kernels():
            kernels.warm_up()
            if self._ell is None:   # (some ms for a long line: not in the first tick)
                self._ell = kernels.ell_rows(self.Mcsr)

    def factor(self, dt: float) -> _Factor:
        """Return the factorised Newmark matrix for step ``dt`` (built once per size)."""
        f = self._factors.get(dt)
        if f is None:
            if not dt > 0:
                raise ValueError(f'time step must be > 0, got {dt!r}')
            f = _Factor(self, dt)
            self._factors[dt] = f
        return f

    def _wire_at(self, sl, N6, dN6, u, v, speed):
        tot = self.z0[sl] + u[sl]
        return float(N6 @ tot), float(N6 @ v[sl] + speed * (dN6 @ tot))

    def reset(self, x0: float, static_force: float) -> None:
        """Put the line in static equilibrium under ``static_force`` at ``x0``, at rest."""
        self.t = 0.0
        self.pos = float(x0)
        self.u = self.static_response(x0, static_force) if static_force else \
            np.zeros(self.ndof)
        self.v = np.zeros(self.ndof)
        self.a = np.zeros(self.ndof)
        self._y1 = np.empty(self.ndof)
        self._du = np.empty(self.ndof)
        self._s = self.u[self.d_c] - self.u[self.d_m]
        self._sd = np.zeros(self.n_droppers)
        self._s_next = None
        self._ahead = None
        self._f_given = 0.0
        self._cd = self.beta * self.k_dropper
        self.speed = 0.0
        self.slack = np.zeros(0, dtype=int)
        self.last_force = float(static_force)
        _, sl, N6, dN6 = self._element(self.pos)
        self._wz, self._wv = self._wire_at(sl, N6, dN6, self.u, self.v, 0.0)
        self._wzs = [(self._wz, self._wv)]
        self.positions = np.array([self.pos])

    def reset_multi(self, xs, static_forces) -> None:
        """Put the line in static equilibrium under ``static_forces[i]`` at ``xs[i]``."""
        xs = [float(x) for x in xs]
        fs = [float(f) for f in static_forces]
        b = np.zeros(self.ndof)
        for x, f in zip(xs, fs):
            _, sl, N6, _ = self._element(x)
            b[sl] += N6 * f
        self.reset(xs[0], 0.0)
        if any(fs):
            self.u = self._static_solve(b)
            self._s = self.u[self.d_c] - self.u[self.d_m]
        self.positions = np.asarray(xs)
        self._wzs = []
        for x in xs:
            _, sl, N6, dN6 = self._element(x)
            self._wzs.append(self._wire_at(sl, N6, dN6, self.u, self.v, 0.0))
        self._wz, self._wv = self._wzs[0]

    def wires(self) -> list[tuple[float, float]]:
        """Wire height and rate along the path at every contact point."""
        return list(self._wzs)

    def adopt(self, other: 'FemCatenary') -> None:
        """Take over the time, contact points and last outputs of ``other`` (same mesh)."""
        self.t = other.t
        self.speed = other.speed
        self.last_force = other.last_force
        self._f_given = other._f_given
        self._wz, self._wv = other._wz, other._wv
        self._wzs = list(other._wzs)

    def wire(self) -> tuple[float, float]:
        """Contact-wire height (m) and its rate along the moving contact point (m/s).

        The rate is the total derivative dw/dt = dw/dt|x + V dw/dx, the wire velocity as
        the panhead sliding along it sees it, so that linear extrapolation over a tick
        follows the wire under the moving contact point.
        """
        return self._wz, self._wv

    def support_uplift(self) -> np.ndarray:
        """Contact-wire displacement from the static shape at every support (m)."""
        return self.u[4 * self.support_nodes]

    def _predict(self, fac: _Factor) -> np.ndarray:
        """Linear predictor: A^-1 (M y1 + K y2) with no dropper or contact correction.

        Since K = (A - c_m M) / c_k, M y1 + K y2 = M (y1 - c_m / c_k y2) + A y2 / c_k,
        so one sparse product with M and one banded solve suffice (one BLAS pass per
        vector update, no temporaries).
        """
        u, v = self.u, self.v
        y1 = self._y1
        if USE_KERNELS:
            if self._ell is None:
                self._ell = kernels.ell_rows(self.Mcsr)
            out = np.empty(self.ndof)
            kernels.predict(u, v, self.a, fac.p_u, fac.p_v, *self._ell, fac.cx_full, fac.a1,
                            fac.fwd, fac.bwd, fac.rdiag, fac.q_u, fac.q_v, y1, out)
            return out
        np.multiply(u, fac.p_u, out=y1)
        daxpy(v, y1, a=fac.p_v)
        daxpy(self.a, y1)
        # Rows of M at anchored dofs are zero, so rhs is zero there as A x = rhs needs.
        rhs = self._mass_product(y1)
        for sl, c in fac.cx_parts:
            rhs[sl] += c * (fac.a1 * u[sl] + v[sl])
        out, info = lapack.dpbtrs(fac.chol, rhs, lower=0, overwrite_b=1)
        if info != 0:
            raise ValueError(f'banded solve failed (info {info})')
        if fac.q_u:
            daxpy(u, out, a=fac.q_u)
            daxpy(v, out, a=fac.q_v)
        return out

    def predict_ahead(self, dt: float, xs=()) -> bool:
        """Solve the next step's linear predictor now (it needs the state, not the force).

        The predictor is most of a step's cost (the banded solve over every dof); done
        between ticks, the next ``step`` only adds the contact and dropper corrections.
        It is kept with the state it was made from and used only if that state is still
        the model's (``_predicted``): a reset, a shift of a moving window or a restored
        snapshot gives the model new state arrays, and the predictor is solved again.
        """
        fac = self.factor(dt)
        self._ahead = (fac, self.u, self.v, self.a, self._predict(fac))
        return True

    def _predicted(self, fac: _Factor) -> np.ndarray:
        """Return this step's linear predictor: the one solved ahead if it is of this state."""
        ahead, self._ahead = self._ahead, None
        if (ahead is not None and ahead[0] is fac and ahead[1] is self.u
                and ahead[2] is self.v and ahead[3] is self.a):
            return ahead[4]
        return self._predict(fac)

    def _mass_product(self, y: np.ndarray) -> np.ndarray:
        """Return M y (a new array), through scipy's CSR kernel without its dispatch."""
        M = self.Mcsr
        if _csr_matvec is None:
            return M @ y
        out = np.zeros(self.ndof)
        _csr_matvec(self.ndof, self.ndof, M.indptr, M.indices, M.data, y, out)
        return out

    def _newmark_update(self, dt: float, u_new: np.ndarray) -> None:
        # a' = 4/dt^2 (u' - u) - 4/dt v - a,  v' = 2/dt (u' - u) - v, in place.
        a, v = self.a, self.v
        if USE_KERNELS:
            kernels.newmark(self.u, u_new, v, a, dt)
        else:
            du = np.subtract(u_new, self.u, out=self._du)
            np.negative(a, out=a)
            daxpy(du, a, a=4.0 / dt ** 2)
            daxpy(v, a, a=-4.0 / dt)
            np.negative(v, out=v)
            daxpy(du, v, a=2.0 / dt)
        self.u = u_new
        # Dropper stretch (known from the solve on the fast path) and its rate.
        s_new = self._s_next
        if s_new is None:
            s_new = u_new[self.d_c] - u_new[self.d_m]
        self._s = s_new
        self._sd = v[self.d_c] - v[self.d_m]

    def _solve(self, fac: _Factor, u_lin: np.ndarray, e, sl, N6, contact):
        """Active-set solve of slack droppers and the contact for one step.

        ``contact`` is None (force prescribed in ``self._f_given``) or a tuple
        (z_head_free, head_compliance): the head height without contact force and its
        drop per newton of contact force (0 for a prescribed head).
        Returns (u_new, contact force); u_new is ``u_lin`` updated in place.
        """
        lo, hi, blk, gd_e, b4 = fac.element_block(self, e)
        N = N6[_W4]
        dgc = N @ gd_e                          # d_i . A^-1 n
        gc = N @ blk                            # A^-1 n on dofs lo:hi
        ngc = float(N @ (b4 @ N))               # n . A^-1 n
        ke = fac.k_eff
        # Linear dropper forces t = T0' - k_eff s with the dropper damping share.
        t0p = self._sd + (2.0 / fac.dt) * self._s
        t0p *= self._cd
        t0p += self.T0
        s_lin = u_lin[self.d_c] - u_lin[self.d_m]
        w_free = float(N6 @ (self.z0[sl] + u_lin[sl]))
        kc = self.contact_stiffness
        if self.slack.size == 0:
            # Fast path: no dropper slack before or after this step.
            if contact is None:
                F = self._f_given
            else:
                zf, ch = contact
                F = max(0.0, kc * (zf - w_free) / (1.0 + kc * (ch + ngc)))
            s_new = dgc * F
            s_new += s_lin
            t = s_new * -ke
            t += t0p
            if t.min() >= 0.0:
                gc *= F
                u_lin[lo:hi] += gc
                self._s_next = s_new
                return u_lin, F
        self._s_next = None
        return self._slack_solve(fac, u_lin, (lo, hi, gc), t0p, s_lin, dgc, ngc, w_free,
                                 contact)

    def _slack_solve(self, fac: _Factor, u_lin, contact_response, t0p, s_lin, dgc, ngc,
                     w_free, contact):
        """Solve the step with slack droppers: the active set, then its corrections.

        ``contact_response`` is (lo, hi, A^-1 n on dofs lo:hi). Returns (u_new, F).
        """
        lo, hi, gc = contact_response
        ke = fac.k_eff
        kc = self.contact_stiffness
        if contact is None and USE_KERNELS:   # a prescribed force: the compiled loop
            F = self._f_given
            S, r, settled = kernels.active_set_force(self.slack, t0p, ke, s_lin, dgc, fac.H,
                                                     F)
            if not settled:
                raise RuntimeError('dropper/contact active set did not settle')
        else:
            S, r, F = active_set(self.slack, t0p, ke, s_lin, dgc, fac.H, ngc, w_free, kc,
                                 contact, self._f_given)
        self.slack = S
        gc *= F
        u_lin[lo:hi] += gc
        # Row by row over each response's reach: r @ GdT[S] copies |S| full rows first
        # (30 us for 5 droppers) and adds 0 to every dof beyond them.
        gdt, spans = fac.GdT, fac.gd_span
        for i, ri in zip(S.tolist(), r.tolist()):
            a, b = spans[i]
            daxpy(gdt[i, a:b], u_lin[a:b], a=ri)
        return u_lin, F

    def step(self, dt: float, x_next: float, force: float) -> None:
        """Advance by ``dt`` with the contact point moving to ``x_next`` under ``force``.

        With ``coupling: head`` the force is turned back into the panhead height the
        pantograph node computed it from (its wire prediction w_n + v_n dt plus
        force / contact_stiffness) and the penalty contact is solved implicitly against
        the line; the wire state then agrees with the contact the line actually felt.
        """
        fac = self.factor(dt)
        u_lin = self._predicted(fac)
        speed = (x_next - self.pos) / dt
        e, sl, N6, dN6 = self._element(x_next)
        if self.coupling == 'head':
            if force > 0:
                zh = self._wz + self._wv * dt + force / self.contact_stiffness
                u_new, f_used = self._solve(fac, u_lin, e, sl, N6, (zh, 0.0))
            else:
                self._f_given = 0.0
                u_new, f_used = self._solve(fac, u_lin, e, sl, N6, None)
        else:
            self._f_given = float(force)
            u_new, f_used = self._solve(fac, u_lin, e, sl, N6, None)
        self._newmark_update(dt, u_new)
        self.t += dt
        self.pos = float(x_next)
        self.speed = speed
        self.last_force = f_used
        self._wz, self._wv = self._wire_at(sl, N6, dN6, self.u, self.v, speed)
        self._wzs[0] = (self._wz, self._wv)
        self.positions[0] = self.pos

    def step_multi(self, dt: float, xs, forces) -> None:
        """Advance by ``dt``, contact point i moving to ``xs[i]`` under ``forces[i]`` (N).

        The forces are prescribed (``coupling: force``): each acts through the shape
        functions at its point, and the slack droppers are solved for their sum.
        """
        if len(xs) == 1:
            self.step(dt, float(xs[0]), float(forces[0]))
            return
        if self.coupling != 'force':
            raise ValueError('several contact points need coupling: force')
        fac = self.factor(dt)
        u_lin = self._predicted(fac)
        els = [self._element(float(x)) for x in xs]
        fs = [float(f) for f in forces]
        blocks = [fac.element_block(self, e[0]) for e in els]
        dg = np.zeros(self.n_droppers)
        for el, f, blk in zip(els, fs, blocks):
            dg += (el[2][_W4] @ blk[3]) * f
        t0p = self._sd + (2.0 / fac.dt) * self._s
        t0p *= self._cd
        t0p += self.T0
        s_lin = u_lin[self.d_c] - u_lin[self.d_m]
        ke = fac.k_eff
        S = self.slack
        if S.size == 0 and (t0p - ke * (s_lin + dg)).min() >= 0.0:
            self._s_next = s_lin + dg
            r = None
        else:
            self._s_next = None
            S, r, _ = active_set(S, t0p, ke, s_lin, dg, fac.H, 0.0, 0.0,
                                 self.contact_stiffness, None, 1.0)
        self.slack = S
        for el, f, (lo, hi, blk, _, _) in zip(els, fs, blocks):
            u_lin[lo:hi] += (el[2][_W4] @ blk) * f
        if r is not None and S.size:
            u_lin += r @ fac.GdT[S]
        self._newmark_update(dt, u_lin)
        speed = (float(xs[0]) - self.positions[0]) / dt
        self.t += dt
        self.pos = float(xs[0])
        self.positions = np.asarray(xs, dtype=float).copy()
        self.speed = speed
        self.last_force = fs[0]
        self._wzs = [self._wire_at(sl, N6, dN6, self.u, self.v, speed)
                     for (_, sl, N6, dN6) in els]
        self._wz, self._wv = self._wzs[0]

    def coupled_step(self, dt: float, x_next: float, panto) -> float:
        """Advance line, contact and a linear pantograph together (monolithic Newmark).

        Returns the contact force at the end of the step (N).
        """
        fac = self.factor(dt)
        u_lin = self._predicted(fac)
        speed = (x_next - self.pos) / dt
        e, sl, N6, dN6 = self._element(x_next)
        zf, ch = panto.predict(dt)
        u_new, F = self._solve(fac, u_lin, e, sl, N6, (zf, ch))
        panto.finish(F)
        self._newmark_update(dt, u_new)
        self.t += dt
        self.pos = float(x_next)
        self.speed = speed
        self.last_force = F
        self._wz, self._wv = self._wire_at(sl, N6, dN6, self.u, self.v, speed)
        self._wzs[0] = (self._wz, self._wv)
        self.positions[0] = self.pos
        return F


def active_set(S, t0p, ke, s_lin, dgc, H, ngc, w_free, kc, contact, f_given):
    """Slack droppers and contact force of one implicit step (small active-set solve).

    Droppers in the slack set S get a correction r_i = -t_i that cancels their linear
    force t = t0p - ke s; with the contact, s = s_lin + H r + dgc F and the wire under
    the contact point w = w_free + dgc . r + ngc F. ``contact`` is None for a prescribed
    force ``f_given``, else (z_head_free, head_compliance). Returns (S, r, F).
    """
    active = contact is not None
    F = 0.0
    r = np.zeros(S.size)
    for _ in range(60):
        m = S.size
        if m:
            Hs = H[S]
            A, rhs, dS = _slack_system(S, Hs, ke, s_lin, t0p, dgc)
        if contact is None or not active:
            F = f_given if contact is None else 0.0
            if m:
                r = _small_solve(A, rhs + (ke * F) * dS) if F else _small_solve(A, rhs)
            if contact is not None:
                w = w_free + float(dS @ r) if m else w_free
                if contact[0] - w > 0:
                    active = True
                    continue
        else:
            zf, ch = contact
            if m:
                r, F = _slack_and_contact(A, rhs, dS, ke, kc, kc * (ch + ngc),
                                          kc * (zf - w_free))
            else:
                F = kc * (zf - w_free) / (1.0 + kc * (ch + ngc))
            if F < 0:
                active = False
                continue
        if m and r.min() <= 0:
            keep = r > 0
            S, r = S[keep], r[keep]
            continue
        new = _new_slack(S, r, F, Hs if m else None, ke, s_lin, t0p, dgc)
        if new.size == 0:
            return S, r, F
        S = np.sort(np.concatenate([S, new]))
    raise RuntimeError('dropper/contact active set did not settle')


def _slack_system(S, Hs, ke, s_lin, t0p, dgc):
    """Return (A, rhs, d_S): the slack droppers' system A r = rhs + ke F d_S."""
    m = S.size
    A = Hs[:, S] * -ke
    A.flat[::m + 1] += 1.0
    rhs = ke * s_lin[S] - t0p[S]
    return A, rhs, dgc[S]


def _slack_and_contact(A, rhs, dS, ke, kc, kc_flex, kc_gap):
    """Solve the slack droppers and the contact force together; return (r, F).

    ``kc_flex`` is kc (head compliance + n . A^-1 n), ``kc_gap`` kc (z_head - w_free).
    """
    m = A.shape[0]
    B = np.empty((m + 1, m + 1))
    B[:m, :m] = A
    B[:m, m] = dS * -ke
    B[m, :m] = dS * kc
    B[m, m] = 1.0 + kc_flex
    b = np.empty(m + 1)
    b[:m] = rhs
    b[m] = kc_gap
    sol = _small_solve(B, b)
    return sol[:m], float(sol[m])


def _new_slack(S, r, F, Hs, ke, s_lin, t0p, dgc) -> np.ndarray:
    """Return the droppers outside S that the corrected step leaves in compression."""
    t = s_lin + dgc * F
    if Hs is not None:
        t += r @ Hs
    t *= -ke
    t += t0p
    if S.size:
        t[S] = 1.0
    return np.flatnonzero(t < 0)


def _small_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a small dense system (LAPACK dgesv directly: numpy's wrapper costs more)."""
    if A.shape[0] == 1:
        return b / A[0, 0]
    _, _, x, info = lapack.dgesv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError('singular active-set system')
    return x


def run_coupled(*args, **kwargs) -> dict:
    """Run monolithically: :func:`panto_ros.physics.simulation.simulate_monolithic`.

    Kept so callers of this name (the EN 50318 validation) run unchanged.
    """
    from panto_ros.physics.simulation import simulate_monolithic
    return simulate_monolithic(*args, **kwargs)
