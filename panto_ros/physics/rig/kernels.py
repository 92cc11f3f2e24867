"""Compiled kernel of the ``model`` predictor's horizon (numba): actuator and pantograph.

:meth:`.compensation.PantographPredictor.forces` runs, each sample, the actuator model
over the horizon under the commands already sent (4 sub-steps a period) and the
pantograph model against that segment: about 30 Python calls a period, 190 us a
sample over the 7-8 periods of a realtime horizon (issue 22). This loop does the same
arithmetic for the common case, held commands and a lumped pantograph on its exact
linear update staying in contact (or out of it) over each period; it reports when a
period leaves that case (a contact switch, a stroke end), and the caller then runs
its Python steps, which resolve it. The results agree to round-off (the 2n x (2n + 4)
update's sums are formed in another order than BLAS's): 1e-12 relative on the forces.

numba is imported by :func:`load` only, as in :mod:`..catenary.kernels` (whose
``AVAILABLE`` it shares); ``cache=True``.
"""

from __future__ import annotations

import numpy as np

from panto_ros.physics.catenary import kernels as _catenary_kernels


def _contact(k, c, zh, vh, zw, vw):
    pen = zh - zw
    if pen <= 0.0:
        return 0.0
    f = k * pen + c * (vh - vw)
    return f if f > 0.0 else 0.0


def _panto_horizon(t, z, v, times, values, h, sub, delay, p00, p01, p10, p11, g0, g1,
                   vmax, lo, hi, x, phi_c, phi_f, ih, iv, se_lo, se_hi, kc, cc, dt, error,
                   out):
    """Fill ``out`` with the contact forces at the ends of ``out.size`` periods.

    The actuator (:meth:`.actuator.Actuator.substep` with held commands ``values`` from
    ``times``) starts at (``t``, ``z``, ``v``); the pantograph's state ``x`` (copied)
    steps by ``phi_c`` / ``phi_f`` (``LinearStepper``: in contact / free) against the
    segment at each period's start. Returns the periods done: fewer than ``out.size``
    where a period leaves the exact linear update (the caller steps them in Python).
    """
    n2 = x.size
    aug = np.empty(n2 + 4)
    xs = x.copy()
    x1 = np.empty(n2)
    aug[n2] = 1.0
    aug[n2 + 1] = 0.0
    nt = times.size
    for k in range(out.size):
        zw, vw = z, v
        for _ in range(sub):
            mid = t + 0.5 * h - delay
            i = nt - 1
            while i > 0 and times[i] > mid:
                i -= 1
            u = values[i]
            z0, v0 = z, v
            z = p00 * z0 + p01 * v0 + g0 * u
            v = p10 * z0 + p11 * v0 + g1 * u
            if abs(v) > vmax or abs(z - z0) > vmax * h:
                v = min(abs(v), vmax) * (1.0 if v >= 0.0 else -1.0)
                dz = z - z0
                if abs(dz) > vmax * h:
                    z = z0 + vmax * h * (1.0 if dz >= 0.0 else -1.0)
            if z < lo or z > hi:
                z = min(max(z, lo), hi)
                v = 0.0
            t += h
        # The pantograph's period against the segment at its start (step_force).
        f0 = _contact(kc, cc, xs[ih], xs[iv], zw, vw)
        for j in range(n2):
            aug[j] = xs[j]
        aug[n2 + 2] = zw
        aug[n2 + 3] = vw
        phi = phi_c if f0 > 0.0 else phi_f
        for r in range(n2):
            s = 0.0
            for j in range(n2 + 4):
                s += phi[r, j] * aug[j]
            x1[r] = s
        f1 = _contact(kc, cc, x1[ih], x1[iv], zw + vw * dt, vw)
        if (f1 > 0.0) != (f0 > 0.0) or not (se_lo <= x1[0] <= se_hi) \
                or not (se_lo <= xs[0] <= se_hi):
            return k
        for j in range(n2):
            xs[j] = x1[j]
        out[k] = _contact(kc, cc, xs[ih], xs[iv], z, v) + error
    return out.size


#: The compiled kernel, set by :func:`load`.
panto_horizon = None


def load() -> bool:
    """Import numba and compile the kernel (lazily, from the disk cache when there)."""
    global panto_horizon, _contact
    if panto_horizon is not None:
        return True
    if not _catenary_kernels.AVAILABLE:
        return False
    try:
        import numba
    except ImportError:
        _catenary_kernels.AVAILABLE = False
        return False
    jit = numba.njit(cache=True, nogil=True)
    _contact = jit(_contact)
    panto_horizon = jit(_panto_horizon)
    return True


def warm_up() -> bool:
    """Compile the kernel now (a tiny model), so that no sample pays for it."""
    if not load():
        return False
    phi = np.zeros((2, 6))
    panto_horizon(0.0, 0.0, 0.0, np.zeros(1), np.zeros(1), 1e-3, 1, 0.0, 1.0, 0.0, 0.0,
                  1.0, 0.0, 0.0, 1.0, -1.0, 1.0, np.zeros(2), phi, phi, 0, 1, -np.inf,
                  np.inf, 1.0, 0.0, 1e-3, 0.0, np.empty(1))
    return True
