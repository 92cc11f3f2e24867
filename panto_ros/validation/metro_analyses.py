"""The analyses of paper 000 (section 4) on the metro multibody pantograph.

Paper: "Research on the Dynamic Characteristics of Pantographs Based on Cartesian
Coordinates", /work/shared/seeds/000_b749e3bf698e8125.txt. Kinematics by eqs. (9)-(10),
the statics of eqs. (25)-(30) with the LU partition, the step lift of Fig. 7 and the
five-body sweep model of eqs. (12)-(24), on
:class:`panto_ros.physics.pantograph.multibody.MultibodyPantograph`. Used by
:mod:`panto_ros.validation.metro` and the tests; the simulator needs none of them.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.integrate import rk4_step
from panto_ros.physics.pantograph import linkage
from panto_ros.physics.pantograph.linkage import G
from panto_ros.physics.pantograph.multibody import BODY_NAMES, COORD_NAMES, MultibodyPantograph


def kinematics(model: MultibodyPantograph, omega_deg: float = 1.0, t_end: float = 45.0,
               dt: float = 0.25) -> dict:
    """Drive the four-body linkage by eq. (10) and solve eqs. (9)-(10) by Newton-Raphson.

    Returns time, lift angle, panhead position, velocity and acceleration (from the
    differentiated constraint equations), and the S-curve's turning points.
    """
    geo = model.geo
    omega = math.radians(omega_deg)
    ks = linkage.kinematic_system(geo, omega)
    q = linkage.assembled_guess(geo)
    ts = np.arange(0.0, t_end + 0.5 * dt, dt)
    out = {k: np.zeros(len(ts)) for k in ('theta', 'x4', 'y4', 'vx4', 'vy4', 'ax4', 'ay4',
                                          'residual')}
    for n, t in enumerate(ts):
        q = ks.solve_positions(q, t)
        qd = ks.solve_velocities(q, t)
        qdd = ks.solve_accelerations(q, qd, t)
        out['theta'][n] = geo.phi0 - q[2]
        out['x4'][n], out['y4'][n] = q[9], q[10]
        out['vx4'][n], out['vy4'][n] = qd[9], qd[10]
        out['ax4'][n], out['ay4'][n] = qdd[9], qdd[10]
        out['residual'][n] = np.max(np.abs(ks.evaluate(q, None, t)[0]))
        # linear extrapolation of the next Newton start
        q = q + qd * dt
    out['t'] = ts
    x = out['x4']
    turning = [i for i in range(1, len(x) - 1) if (x[i] - x[i - 1]) * (x[i + 1] - x[i]) <= 0]
    out['turning_idx'] = turning
    out['turning_x'] = [float(x[i]) for i in turning]
    out['turning_deg'] = [math.degrees(out['theta'][i]) for i in turning]
    # the S: falls to a minimum, rises to a maximum, falls again
    if len(turning) >= 2:
        out['s_amplitude'] = float(x[turning[1]] - x[turning[0]])
    else:
        out['s_amplitude'] = float('nan')
    return out


def statics_lu(model: MultibodyPantograph, height: float, contact_force: float,
               mu0: float = 0.1) -> dict:
    """Lifting force for ``contact_force`` at panhead ``height`` by eqs. (25)-(29).

    Five bodies, force elements rigid (Fig. 4). The positions come from Newton-Raphson
    on the 15 constraints with the driving constraint ``y5 = ys = height + mu0``. Then
    (a) eq. (29): the driving row is left out, Phi_q (14 x 15) is split by an LU
    factorisation with pivoting into dependent ``u`` and independent ``w`` coordinates,
    and the contact force enters as the applied force ``-fc`` on y5; (29) is linear in
    f0 and solved for it. (b) eq. (28): with that f0 and the driving row kept, the
    multipliers are ``lambda = Phi_q^-T F`` and the driving row's multiplier is the
    contact force, which must return ``contact_force``.
    """
    import scipy.linalg

    geo = model.geo
    ys = height + mu0
    sys_, drive_row = linkage.static_system(geo, mu0, ys)
    q0 = linkage.assembled_guess(geo, 5, model.theta_at_height(height))
    q0[13] = ys
    q = sys_.solve_positions(q0)
    _, jac, _, _ = sys_.evaluate(q)

    def forces(f0, fc):
        f = np.zeros(15)
        for i in range(4):
            f[3 * i + 1] = -model.m[i] * G
        f[2] = f0 * geo.d6          # lifting moment on phi1 (see module docstring)
        f[13] = -fc                 # the wire pushes body 5 down
        return f

    # (a) eq. (26)-(29) on the 14 constraints without the driving row
    a = np.delete(jac, drive_row, axis=0)
    perm, _, _ = scipy.linalg.lu(a.T)   # a.T = P L U: pivot rows of a.T = dependent coords
    order = np.argmax(perm, axis=0)     # row of a.T that P moved to position k
    u = list(order[:a.shape[0]])
    w = [i for i in range(15) if i not in u]
    phi_u, phi_w = a[:, u], a[:, w]
    cond = np.linalg.solve(phi_u, phi_w)        # Phi_u^-1 Phi_w

    def residual(f0):
        f = forces(f0, contact_force)
        return float((cond.T @ f[u] - f[w])[0])
    r0, r1 = residual(0.0), residual(1.0)
    f0 = -r0 / (r1 - r0)
    # (b) eq. (28) with the driving constraint: the contact force as a multiplier
    lam = np.linalg.solve(jac.T, forces(f0, 0.0))
    return {'height': height, 'ys': ys, 'f0': f0, 'fc_multiplier': float(lam[drive_row]),
            'independent': [COORD_NAMES[i] if i < 12 else f'body5_{"xyz"[i - 12]}'
                            for i in w],
            'theta_deg': math.degrees(geo.phi0 - q[2]), 'residual_29': residual(f0)}


def statics_fit(model: MultibodyPantograph, heights=None, forces=(70.0, 110.0, 150.0),
                mu0: float = 0.1, datum: str = 'panhead') -> dict:
    """Fit eq. (30) ``f0 = -a1 - a2 fc - a3 ys`` to the statics every 0.1 m, 0.4-1.4 m.

    ``datum``: ``panhead`` takes ys as the panhead height above the lower-arm pivot,
    ``body5`` as the driven body's position (panhead + mu0).
    """
    heights = np.round(np.arange(0.4, 1.4001, 0.1), 10) if heights is None else heights
    rows = []
    for h in heights:
        for fc in forces:
            r = statics_lu(model, float(h), float(fc), mu0)
            rows.append((r['ys'] if datum == 'body5' else h, fc, r['f0'], r['fc_multiplier']))
    arr = np.array(rows)
    a = np.column_stack([-np.ones(len(arr)), -arr[:, 1], -arr[:, 0]])
    coef, *_ = np.linalg.lstsq(a, arr[:, 2], rcond=None)
    fit = a @ coef
    return {'a1': float(coef[0]), 'a2': float(coef[1]), 'a3': float(coef[2]),
            'rows': arr.tolist(), 'rms_fit_error': float(np.sqrt(np.mean((fit - arr[:, 2]) ** 2))),
            'max_multiplier_error': float(np.max(np.abs(arr[:, 3] - arr[:, 1])))}


def body_accelerations(model: MultibodyPantograph, xr: np.ndarray, xrd: np.ndarray) -> dict:
    """Vertical CM accelerations of bodies 1-4 (m/s^2) from a reduced state and its rate."""
    th, thd, thdd = xr[0], xr[2], xrd[2]
    s = model.fk.solve(th)
    out = {}
    for name, key in zip(BODY_NAMES[:3], ('r1', 'r2', 'r3')):
        out[name] = s['dd' + key][1] * thd * thd + s['d' + key][1] * thdd
    out['panhead'] = xrd[3]
    return out


def step_lift(model: MultibodyPantograph, forces=(-8700.0, -6500.0), switch: float = 5.0,
              t_end: float = 10.0, dt: float = 1e-3, record_every: int = 10,
              project: bool = True) -> dict:
    """Free lifting from the housed position with a step lifting force (section 4).

    The model's own f0 is replaced by ``forces[0]`` until ``switch`` s, then
    ``forces[1]``; no contact (the fifth body removed). Integrates the model's own
    formulation with RK4 and :meth:`MultibodyPantograph.project` after each step
    (``project=False``: Baumgarte stabilisation alone). ``max_drift`` is the largest
    constraint violation seen after any step, before its projection.
    """
    saved = model.f0
    try:
        th0 = model.theta_lo
        s = model.fk.solve(th0, 0)
        # head resting on its suspension: f1 = m4 g at rel = 0
        xr = np.array([th0, s['g'][1] + model.geo.d3, 0.0, 0.0])
        x = model.state_from_reduced(xr)
        n = int(round(t_end / dt))
        rec = {k: [] for k in ('t', 'theta', 'y4', 'lower_arm', 'push_rod', 'upper_frame',
                               'panhead', 'drift', 'branch')}
        drift = 0.0
        for i in range(n + 1):
            t = i * dt
            model.f0 = forces[0] if t < switch else forces[1]

            def f(tt, xx):
                return model.rhs(tt, xx, 0.0, 0.0)
            if i % record_every == 0:
                xr = model.reduced_of(x)
                xrd = model.reduced_of(f(t, x))
                acc = body_accelerations(model, xr, xrd)
                rec['t'].append(t)
                rec['theta'].append(xr[0])
                rec['y4'].append(xr[1])
                for k, v in acc.items():
                    rec[k].append(v)
                rec['drift'].append(model.constraint_error(x))
                rec['branch'].append(model.assembly_branch(x))
            if i == n:
                break
            try:
                x = rk4_step(f, t, x, dt)
            except ValueError:
                # the linkage has passed its toggle: the frame no longer assembles
                out = {k: np.array(v) for k, v in rec.items()}
                out.update(max_drift=drift, x_end=x, toggle_time=t)
                return out
            drift = max(drift, model.constraint_error(x))
            if project:
                x = model.project(x)
        out = {k: np.array(v) for k, v in rec.items()}
        out['max_drift'] = drift
        out['x_end'] = x
        out['toggle_time'] = None
        return out
    finally:
        model.f0 = saved


def five_body_excited(model: MultibodyPantograph, amplitude: float, freq: float,
                      mu0: float = 0.1, k0: float = 50_000.0, alpha: float = 20.0,
                      beta: float = 20.0):
    """Build the paper's five-body sweep model (eqs. 12-24), first-kind Lagrange form.

    Body 5 (Table 3: m5, I5) keeps ``x5 = x4`` (eq. 16) and ``phi5 = 0`` (eq. 17) and is
    driven as ``y5 = y_c(t) = working_height + mu0 + A sin(2 pi f t)`` (eq. 18); the
    contact element between it and the panhead is ``fc = k0 (y4 - (y5 - mu0))`` (Table 3
    k0; mu0 is body 5's offset above the contact point, as in the statics). 13
    constraints on 15 coordinates (eq. 19). Returns ``(system, f(t, x), x0)`` with ``x``
    the 15 coordinates and 15 velocities, ``x0`` the static state at ``t = 0``.
    """
    geo = model.geo
    w = 2.0 * math.pi * freq
    y5_0 = model.working_height + mu0

    def drive(t):
        return (y5_0 + amplitude * math.sin(w * t), amplitude * w * math.cos(w * t),
                -amplitude * w * w * math.sin(w * t))
    cons = linkage.frame_joints(geo) + [
        linkage.Revolute(2, (geo.l5, 0.0), 3, (0.0, -geo.d3), rows=(0,), label='J5'),
        linkage.Coordinate(((11, 1.0),), label='phi4'),
        linkage.Coordinate(((12, 1.0), (9, -1.0)), label='x5-x4'),
        linkage.Coordinate(((14, 1.0),), label='phi5'),
        linkage.Coordinate(((13, 1.0),), func=drive, label='drive'),
    ]
    system = linkage.CartesianSystem(5, cons)
    extra = getattr(model, 'extra', {'m5': 0.001, 'I5': 0.01})
    m5, i5 = extra['m5'], extra['I5']
    mass = np.concatenate([model.mass_diag, [m5, m5, i5]])
    n = 15

    def f(t, x):
        q, qd = x[:n], x[n:]
        phi, jac, nu, gam = system.evaluate(q, qd, t)
        fc = k0 * (q[10] - (q[13] - mu0))
        Q = np.concatenate([model.cartesian_forces(q[:12], qd[:12], fc, 0.0), [0.0, fc, 0.0]])
        m = system.m
        kkt = np.zeros((n + m, n + m))
        kkt[:n, :n] = np.diag(mass)
        kkt[:n, n:] = jac.T
        kkt[n:, :n] = jac
        rhs = np.concatenate([Q, gam - 2.0 * alpha * (jac @ qd - nu) - beta ** 2 * phi])
        return np.concatenate([qd, np.linalg.solve(kkt, rhs)[:n]])

    xr = model.static_reduced(0.0, k0)
    xc = model.cartesian_of(xr)
    q0 = np.concatenate([xc[:12], [xc[9], y5_0, 0.0]])
    qd0 = np.concatenate([xc[12:], [0.0, 0.0, 0.0]])
    q0, qd0 = system.project(q0, qd0, 0.0)
    return system, f, np.concatenate([q0, qd0])
