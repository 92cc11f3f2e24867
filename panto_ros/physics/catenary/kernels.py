"""Compiled kernels of the FE line's step (numba): the predictor and the Newmark update.

The FE step is a banded Cholesky solve of the whole line per tick, plus a few vector
passes. LAPACK's ``dpbtrs`` on the band of 5 spends most of its time in per-column
call overhead (about 220 us for the 8164 dofs of the EN 50318 window, issue 19); the
same two triangular sweeps as plain loops, with the right-hand side (mass product, the
open ends' damping) formed in the forward sweep's own pass and the reciprocal of the
diagonal taken once, run in a third of that. The arithmetic is that of the LAPACK
path up to round-off (the sums and products are the same, their order and the
division by the diagonal differ): the step's results agree to about 1e-15 relative.

numba is imported only by :func:`load`, when a line first builds its factor: a process
that imports the FE line but never steps it (the modal window, a config check) does
not pay its import (0.2-0.8 s). ``load`` returns False where numba is not installed or
does not import; the FE line then uses LAPACK (fem.py), with the same results up to
that round-off. The first call in a fresh install compiles (6-12 s on the 2-core VM
under load 4-5), cached on disk (``cache=True``: ``__pycache__`` beside this file where
it is writable, else ``NUMBA_CACHE_DIR`` or numba's user cache); every later process
loads the cache (0.3-0.6 s with the import). ``warm_up`` does either before a run's
first tick.
"""

from __future__ import annotations

import importlib.util

import numpy as np

#: Whether numba is installed (found, not yet imported); False after a failed import.
AVAILABLE = importlib.util.find_spec('numba') is not None


def _predict(u, v, a, p_u, p_v, m_idx, m_val, cx, a1, fwd, bwd, rdiag, q_u, q_v, y1, out):
    """Return in ``out`` A^-1 (M (p_u u + p_v v + a) + cx (a1 u + v)) + q_u u + q_v v.

    A = U^T U (band of 5). ``fwd[j, d - 1]`` is U[j - d, j] / U[j, j] and ``bwd[j, d - 1]``
    U[j, j + d] / U[j, j] (zero outside the matrix), ``rdiag`` 1 / U[j, j]; M is
    given row by row as 6 (column, value) pairs (``m_idx``, ``m_val``, padded with
    zeros); ``cx`` is the open ends' diagonal damping over c_k (zero elsewhere).
    ``y1`` is scratch. In each sweep the term of the previous row comes last, so that
    only one multiply-subtract a row waits for it.
    """
    n = u.size
    for i in range(n):
        y1[i] = u[i] * p_u + v[i] * p_v + a[i]
    # Forward sweep U^T w = rhs, each row's right-hand side formed as it is reached.
    for j in range(n):
        s = (m_val[j, 0] * y1[m_idx[j, 0]] + m_val[j, 1] * y1[m_idx[j, 1]]
             + m_val[j, 2] * y1[m_idx[j, 2]] + m_val[j, 3] * y1[m_idx[j, 3]]
             + m_val[j, 4] * y1[m_idx[j, 4]] + m_val[j, 5] * y1[m_idx[j, 5]])
        c = cx[j]
        if c != 0.0:
            s += c * (a1 * u[j] + v[j])
        s *= rdiag[j]
        if j >= 5:
            s -= (fwd[j, 4] * out[j - 5] + fwd[j, 3] * out[j - 4] + fwd[j, 2] * out[j - 3]
                  + fwd[j, 1] * out[j - 2])
            out[j] = s - fwd[j, 0] * out[j - 1]
        else:
            for d in range(j, 0, -1):
                s -= fwd[j, d - 1] * out[j - d]
            out[j] = s
    # Backward sweep U x = w.
    for j in range(n - 1, -1, -1):
        s = out[j] * rdiag[j]
        if j + 5 < n:
            s -= (bwd[j, 4] * out[j + 5] + bwd[j, 3] * out[j + 4] + bwd[j, 2] * out[j + 3]
                  + bwd[j, 1] * out[j + 2])
            out[j] = s - bwd[j, 0] * out[j + 1]
        else:
            for d in range(n - 1 - j, 0, -1):
                s -= bwd[j, d - 1] * out[j + d]
            out[j] = s
    if q_u != 0.0 or q_v != 0.0:
        for i in range(n):
            out[i] += q_u * u[i] + q_v * v[i]


def scaled_factor(chol: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``fwd``, ``bwd`` and ``rdiag`` of :func:`predict` from LAPACK's upper band."""
    kd, n = chol.shape[0] - 1, chol.shape[1]
    if kd != 5:
        raise ValueError(f'the kernels take a band of 5, got {kd}')
    rdiag = 1.0 / chol[kd]
    fwd = np.zeros((n, 5))
    bwd = np.zeros((n, 5))
    for d in range(1, 6):
        # U[j - d, j] sits in row kd - d of column j.
        fwd[d:, d - 1] = chol[kd - d, d:] * rdiag[d:]
        bwd[:n - d, d - 1] = chol[kd - d, d:] * rdiag[:n - d]
    return fwd, bwd, rdiag


def ell_rows(csr) -> tuple[np.ndarray, np.ndarray]:
    """Return a CSR matrix of at most 6 entries a row as (columns, values), n x 6 each.

    The FE line's M has 6 (a node's two Hermite dofs and its neighbours' on one wire).
    """
    n = csr.shape[0]
    counts = np.diff(csr.indptr)
    if counts.max(initial=0) > 6:
        raise ValueError(f'a row has {counts.max()} entries; the kernels take 6')
    idx = np.repeat(np.arange(n)[:, None], 6, axis=1)
    val = np.zeros((n, 6))
    for j in range(n):
        a, b = csr.indptr[j], csr.indptr[j + 1]
        idx[j, :b - a] = csr.indices[a:b]
        val[j, :b - a] = csr.data[a:b]
    return idx, val


def _newmark(u, u_new, v, a, dt):
    """Update ``a`` and ``v`` in place (Newmark average acceleration).

    a' = 4/dt^2 (u' - u) - 4/dt v - a and v' = 2/dt (u' - u) - v.
    """
    c2, c4, c1 = 4.0 / dt ** 2, -4.0 / dt, 2.0 / dt
    for i in range(u.size):
        du = u_new[i] - u[i]
        vi = v[i]
        a[i] = (c2 * du - a[i]) + c4 * vi
        v[i] = c1 * du - vi


def _solve_small(A, b):
    """Solve A x = b in place of copies (Gaussian elimination, partial pivoting)."""
    m = b.size
    if m == 1:
        return b / A[0, 0]
    A = A.copy()
    x = b.copy()
    for k in range(m):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, m):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            raise ZeroDivisionError('singular active-set system')
        if p != k:
            for j in range(m):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, m):
            f = A[i, k] / A[k, k]
            if f != 0.0:
                for j in range(k + 1, m):
                    A[i, j] -= f * A[k, j]
                x[i] -= f * x[k]
    for k in range(m - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, m):
            s -= A[k, j] * x[j]
        x[k] = s / A[k, k]
    return x


def _active_set_force(S, t0p, ke, s_lin, dgc, H, F):
    """Slack droppers of a step under a prescribed contact force ``F`` (fem.active_set).

    Returns (S, r, settled): the slack set, the corrections r_i = -t_i cancelling their
    linear forces, and whether the set settled within 60 rounds.
    """
    nd = s_lin.size
    r = np.zeros(S.size)
    for _ in range(60):
        m = S.size
        if m:
            A = np.empty((m, m))
            b = np.empty(m)
            for i in range(m):
                for j in range(m):
                    A[i, j] = H[S[i], S[j]] * -ke
                A[i, i] += 1.0
                b[i] = (ke * s_lin[S[i]] - t0p[S[i]]) + (ke * F) * dgc[S[i]]
            r = _solve_small(A, b)
            if r.min() <= 0:
                keep = r > 0
                S = S[keep]
                r = r[keep]
                continue
        t = s_lin + dgc * F
        for i in range(m):
            ri = r[i]
            for j in range(nd):
                t[j] += ri * H[S[i], j]
        n_new = 0
        for j in range(nd):
            t[j] = t[j] * -ke + t0p[j]
        for i in range(m):
            t[S[i]] = 1.0
        for j in range(nd):
            if t[j] < 0:
                n_new += 1
        if n_new == 0:
            return S, r, True
        new = np.empty(n_new, dtype=np.int64)
        k = 0
        for j in range(nd):
            if t[j] < 0:
                new[k] = j
                k += 1
        S = np.sort(np.concatenate((S, new)))
    return S, r, False


def _stretch(PhiD, a, out):
    """Set ``out`` = PhiD a (the droppers' stretches of modal coordinates ``a``).

    Compiled with reassociation allowed, so the sums vectorise (as BLAS's do): this
    product (54 x 617 for the EN 50318 window) is most of a modal step's cost.
    """
    nd, n = PhiD.shape
    for d in range(nd):
        x = 0.0
        for m in range(n):
            x += PhiD[d, m] * a[m]
        out[d] = x


def _modal_steps(q, qd, qdd, slack, xs, off, pos, forces, dt, x_nodes, Phi, z0n, inv, b1,
                 b2, PhiD, G, H, t0p, ke):
    """Step a closed modal window (realtime.py) ``xs.size`` times under prescribed forces.

    The arithmetic of ``ModalWindowCatenary.step`` without open ends, one step per
    contact position ``xs[k]`` (m along the line; ``off``, the window's start; ``pos``,
    the position before the first step) under ``forces[k]``, from the modal state
    ``q``, ``qd``, ``qdd`` and the slack set ``slack`` (left as they are).
    ``x_nodes`` are the window mesh's node positions, ``Phi`` its modes (dofs x modes),
    ``z0n`` the static shape, ``PhiD`` the droppers' stretch per mode (droppers x
    modes) and ``G`` each dof's unit load's (dofs x droppers, the step's
    ``PhiD (inv Phi[dof])``: the contact load's stretches from 4 of its rows instead of
    a product over the modes). Returns the state after the last step (q, qd, qdd, slack
    set), the wire height and rate after each step, and whether every active set
    settled (if not, what follows the step that did not is not computed).
    """
    q = q.copy()
    qd = qd.copy()
    qdd = qdd.copy()
    out_z = np.empty(xs.size)
    out_v = np.empty(xs.size)
    n = q.size
    nd = t0p.size
    nn = x_nodes.size
    q_lin = np.empty(n)
    gc = np.empty(n)
    phi = np.empty(n)
    dphi = np.empty(n)
    s_lin = np.empty(nd)
    dgc = np.empty(nd)
    c2, c4, c1 = 4.0 / dt ** 2, 4.0 / dt, 2.0 / dt
    S = slack
    for k in range(xs.size):
        x = xs[k] - off
        speed = (xs[k] - pos) / dt
        pos = xs[k]
        lo, hi = 0, nn          # bisect_right(x_nodes, x) - 1, kept on an element
        while lo < hi:
            mid = (lo + hi) // 2
            if x < x_nodes[mid]:
                hi = mid
            else:
                lo = mid + 1
        e = min(max(lo - 1, 0), nn - 2)
        xa = x_nodes[e]
        h = x_nodes[e + 1] - xa
        xi = (x - xa) / h
        xi2 = xi * xi
        xi3 = xi2 * xi
        n1, n2 = 1.0 - 3 * xi2 + 2 * xi3, h * (xi - 2 * xi2 + xi3)
        n3, n4 = 3 * xi2 - 2 * xi3, h * (xi3 - xi2)
        d1, d2 = (-6 * xi + 6 * xi2) / h, 1.0 - 4 * xi + 3 * xi2
        d3, d4 = (6 * xi - 6 * xi2) / h, 3 * xi2 - 2 * xi
        r0 = 4 * e
        z0 = n1 * z0n[r0] + n2 * z0n[r0 + 1] + n3 * z0n[r0 + 4] + n4 * z0n[r0 + 5]
        dz0 = d1 * z0n[r0] + d2 * z0n[r0 + 1] + d3 * z0n[r0 + 4] + d4 * z0n[r0 + 5]
        for m in range(n):
            p0, p1, p4, p5 = Phi[r0, m], Phi[r0 + 1, m], Phi[r0 + 4, m], Phi[r0 + 5, m]
            phi[m] = n1 * p0 + n2 * p1 + n3 * p4 + n4 * p5
            dphi[m] = d1 * p0 + d2 * p1 + d3 * p4 + d4 * p5
            q_lin[m] = b1[m] * q[m] + b2[m] * qd[m] + inv[m] * qdd[m]
            gc[m] = phi[m] * inv[m]
        _stretch(PhiD, q_lin, s_lin)
        for d in range(nd):
            dgc[d] = n1 * G[r0, d] + n2 * G[r0 + 1, d] + n3 * G[r0 + 4, d] + n4 * G[r0 + 5, d]
        F = forces[k]
        taut = S.size == 0
        if taut:
            for d in range(nd):
                if t0p[d] - ke * (s_lin[d] + dgc[d] * F) < 0.0:
                    taut = False
                    break
        if taut:
            S = S[:0]
            for m in range(n):
                q_lin[m] += gc[m] * F
        else:
            S, r, settled = _active_set_force(S, t0p, ke, s_lin, dgc, H, F)
            if not settled:
                return q, qd, qdd, S, out_z, out_v, False
            for m in range(n):
                q_lin[m] += gc[m] * F
            for m in range(n):
                corr = 0.0
                for i in range(S.size):
                    corr += r[i] * PhiD[S[i], m]
                q_lin[m] += corr * inv[m]
        zw, pv, pz = 0.0, 0.0, 0.0
        for m in range(n):      # Newmark (average acceleration), then the wire there
            qn = q_lin[m]
            dq = qn - q[m]
            qdd[m] = (c2 * dq - c4 * qd[m]) - qdd[m]
            qd[m] = c1 * dq - qd[m]
            q[m] = qn
            zw += phi[m] * qn
            pv += phi[m] * qd[m]
            pz += dphi[m] * qn
        out_z[k] = z0 + zw
        out_v[k] = pv + speed * (dz0 + pz)
    return q, qd, qdd, S, out_z, out_v, True

#: The compiled kernels, set by :func:`load`.
predict = newmark = active_set_force = modal_steps = None


def load() -> bool:
    """Import numba and compile the kernels (lazily, from the disk cache when there).

    Returns False, and sets ``AVAILABLE`` False, where numba is missing or fails to import.
    """
    global AVAILABLE, predict, newmark, active_set_force, modal_steps, _solve_small, \
        _active_set_force, _stretch
    if predict is not None:
        return True
    if not AVAILABLE:
        return False
    try:
        import numba
    except ImportError:  # a broken install: the LAPACK path remains
        AVAILABLE = False
        return False
    jit = numba.njit(cache=True, nogil=True)
    _solve_small = jit(_solve_small)   # called by active_set_force, so compiled too
    newmark = jit(_newmark)
    active_set_force = _active_set_force = jit(_active_set_force)  # modal_steps calls it
    _stretch = numba.njit(cache=True, nogil=True, fastmath={'reassoc', 'contract'})(_stretch)
    modal_steps = numba.njit(cache=True, nogil=True, fastmath={'reassoc', 'contract'})(
        _modal_steps)
    predict = jit(_predict)
    return True


def warm_up() -> None:
    """Compile the kernels now (a tiny system), so that no tick pays for it."""
    if not load():
        return
    n = 8
    z = np.zeros(n)
    idx = np.repeat(np.arange(n)[:, None], 6, axis=1)
    predict(z, z, z, 1.0, 1.0, idx, np.zeros((n, 6)), z, 1.0, np.zeros((n, 5)),
            np.zeros((n, 5)), np.ones(n), 0.0, 0.0, np.empty(n), np.empty(n))
    newmark(z, z.copy(), z.copy(), z.copy(), 1e-3)
    active_set_force(np.zeros(0, dtype=np.int64), np.ones(n), 1.0, z, z, np.eye(n), 0.0)
    x = np.arange(3.0)
    modal_steps(z, z, z, np.zeros(0, dtype=np.int64), x[1:2], 0.0, 0.0, x[:1], 1e-3, x,
                np.zeros((12, n)), np.zeros(12), z, z, z, np.zeros((2, n)), np.zeros((12, 2)),
                np.eye(2), np.ones(2), 1.0)
