"""Cartesian multibody metro pantograph (paper 000, Table 2 geometry, Table 3 data).

Paper: "Research on the Dynamic Characteristics of Pantographs Based on Cartesian
Coordinates", /work/shared/seeds/000_b749e3bf698e8125.txt. The linkage machinery is in
:mod:`.linkage`; this module holds the model used by the simulator and the node. The
paper's analyses (kinematics, statics, step lift, five-body sweep) are in
:mod:`panto_ros.validation.metro_analyses`.

Model (two degrees of freedom, as the paper says after eq. 14): the frame's lift angle
``theta = phi0 - phi1`` and the panhead's vertical position ``y4``; the panhead hangs on
the suspension spring-damper (k1, c1) at the upper frame's point g + d3 and keeps
phi4 = 0 (eq. 7); the lower arm carries the torsional damper c2 and the lifting moment
of the rope force f0 at radius d6 (eqs. 11, 22). Two formulations give the same motion:

* ``cartesian``: the first-kind Lagrange equations (13)-(14) in the 12 absolute
  coordinates of bodies 1-4 with the 10 constraints J1-J4, the x part of J5 (eq. 15)
  and phi4 = 0, Baumgarte-stabilised, with :meth:`project` as the post-step projection.
* ``reduced`` (default, real time): coordinate partitioning to the independent
  coordinates (theta, y4) with the exact closed-form kinematics of
  :class:`.linkage.FrameKinematics`: ``m(theta) theta'' + 1/2 m'(theta) theta'^2 = Q``,
  the projection of eq. (13) onto the constraint manifold. No drift by construction.

Corrections to the printed equations (NOTES.md, "000"), stated once here:

* Lifting turns the lower arm as ``phi1 = phi0 - omega t``; the lifting moment is
  therefore ``+f0 d6`` on phi1 (eq. 22 and eq. 10 flip together), a negative f0 lifts.
  The force components along the arm in eq. (22) pass through the pivot and only load
  the pivot; the moment alone is applied.
* The suspension force acts on the upper frame with the sign virtual work gives:
  ``Q_phi3 = -f1 l5 cos(phi3)``, ``Q_y3 = -f1``.
* Eq. (23) omits the d3 offset: ``f1 = -k1 (y4 - y3 - l5 sin(phi3) - d3 - mu1) - c1 (...)``
  with ``mu1 = m4 g / k1`` (Table 3), so the head's own weight puts it at the hinge.
* c2 is 10 N m s per degree (Table 3 prints "Ns/deg").

Assumptions not in the paper: the end stops. A real pantograph rests on the base frame
when housed and has an upper stop below its toggle (the Table 2 linkage toggles at
54.5 deg of lift). Both are one-sided rotational spring-dampers on theta (config:
``stops``), by default at 0 and 50 deg.
"""

from __future__ import annotations

import math

import numpy as np

from panto_ros.physics.pantograph import linkage
from panto_ros.physics.pantograph.base import Pantograph
from panto_ros.physics.pantograph.linkage import FrameKinematics, FrameTerms, G, Geometry
from panto_ros.physics.params import ConfigError, ParamReader

BODY_NAMES = ('lower_arm', 'push_rod', 'upper_frame', 'panhead')
COORD_NAMES = tuple(f'{b}_{c}' for b in BODY_NAMES for c in ('x', 'y', 'phi'))


class MultibodyPantograph(Pantograph):
    """The metro pantograph of paper 000 with its lifting force as the static uplift.

    State ``x``: ``reduced``: ``(theta, y4, theta', y4')``; ``cartesian``: the 12
    coordinates of bodies 1-4 and their 12 velocities. ``head`` returns the panhead's
    vertical position relative to ``working_height`` above the lower-arm pivot. The
    actuator input ``fa`` (N) adds to the rope pull: positive ``fa`` lifts
    (``f0_eff = f0 - fa``).
    """

    dof_names = ('lift_angle',) + COORD_NAMES
    #: Names of the coordinates of :meth:`linearise` (``dof_names`` names the JointState).
    linearised_names = ('lift_angle', 'panhead_y')

    def __init__(self, geo: Geometry, masses, inertias, *, k1: float, c1: float, c2: float,
                 working_height: float, static_force: float | None = None,
                 lift_force: float | None = None, stops=((0.0, 50.0),), stop_stiffness=1e6,
                 stop_damping=2e4, formulation: str = 'reduced', baumgarte=(20.0, 20.0),
                 name: str = ''):
        self.name = name
        self.geo = geo
        self.m = tuple(float(v) for v in masses)
        self.inertia = tuple(float(v) for v in inertias)
        self.k1, self.c1, self.c2 = float(k1), float(c1), float(c2)
        self.mu1 = self.m[3] * G / self.k1
        self.d6 = geo.d6
        self.inv_m4 = 1.0 / self.m[3]
        self.working_height = float(working_height)
        self.theta_lo, self.theta_hi = (math.radians(v) for v in stops[0])
        self.k_stop, self.c_stop = float(stop_stiffness), float(stop_damping)
        if formulation not in ('reduced', 'cartesian'):
            raise ValueError(f'formulation must be reduced or cartesian, got {formulation!r}')
        self.formulation = formulation
        self.alpha, self.beta = baumgarte
        self.fk = FrameKinematics(geo)
        self._cache_key, self._cache_val = None, None
        self.terms = FrameTerms(self.fk, self.m, self.inertia)
        self.system = linkage.dynamic_system(geo)
        self.mass_diag = np.array([v for i in range(4) for v in
                                   (self.m[i], self.m[i], self.inertia[i])])
        self.fast_constraints = linkage.DynamicConstraints(geo)
        self._kkt = np.zeros((12 + self.system.m, 12 + self.system.m))
        self._kkt[:12, :12] = np.diag(self.mass_diag)
        self.theta_work = self.theta_at_height(self.working_height)
        if lift_force is not None:
            self.f0 = float(lift_force)
        else:
            fc = 0.0 if static_force is None else float(static_force)
            self.f0 = self.lift_force_for(self.working_height, fc)
        self.static_force = static_force

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_params(cls, p, name: str):
        """Build from a config's ``parameters`` (see config/pantographs/metro_multibody)."""
        g = p.section('geometry_mm')
        keys = ('l1', 'l2', 'l3', 'l4', 'l5', 'd1', 'd2', 'd3', 'd4', 'd5', 'd6')
        vals = {k: g.number(k, positive=True) / 1000.0 for k in keys}
        g.done()
        geo = Geometry(**vals, phi0=math.radians(p.number('phi0_deg')))
        masses = p.vector('masses', length=4, positive=True)
        inertias = p.vector('inertias', length=4, positive=True)
        k1 = p.number('head_stiffness', positive=True)
        c1 = p.number('head_damping', nonneg=True)
        c2 = p.number('arm_damping_per_deg', nonneg=True) * 180.0 / math.pi
        wh = p.number('working_height', positive=True)
        static_force = p.number('static_force', nonneg=True) if p.has('static_force') else None
        lift_force = p.number('lift_force') if p.has('lift_force') else None
        if (static_force is None) == (lift_force is None):
            raise ConfigError(f'{p.where}: give exactly one of static_force, lift_force')
        s = p.section('stops')
        lo_deg = s.number('lower_deg', minimum=-10.0, maximum=10.0)
        hi_deg = s.number('upper_deg', maximum=90.0)
        if not hi_deg > lo_deg:
            raise ConfigError(f'{s.where}: upper_deg must be above lower_deg')
        stops = ((lo_deg, hi_deg),)
        ks = s.number('stiffness', positive=True)
        cs = s.number('damping', nonneg=True)
        s.done()
        formulation = p.string('formulation', 'reduced', choices=('reduced', 'cartesian'))
        bg = p.vector('baumgarte', [20.0, 20.0], length=2, nonneg=True)
        # body 5 (contact/exciter body), the exciter spring k0 and mu0 belong to the rig of
        # the paper's statics and sweep; kept in ``extra`` for panto_ros.validation.metro
        cb = p.section('contact_body') if p.has('contact_body') else ParamReader({}, p.where)
        extra = {'m5': cb.number('mass', 0.001, positive=True),
                 'I5': cb.number('inertia', 0.01, positive=True),
                 'k0': p.number('exciter_stiffness', 50_000.0, positive=True),
                 'mu0': p.number('mu0', 0.1)}
        cb.done()
        obj = cls(geo, masses, inertias, k1=k1, c1=c1, c2=c2, working_height=wh,
                  static_force=static_force, lift_force=lift_force, stops=stops,
                  stop_stiffness=ks, stop_damping=cs, formulation=formulation,
                  baumgarte=tuple(bg), name=name)
        obj.extra = extra
        return obj

    # ------------------------------------------------------------------ kinematic helpers
    def theta_at_height(self, height: float) -> float:
        """Lift angle at which the rigid panhead (y_g + d3) is ``height`` above the pivot."""
        lo, hi = 0.0, math.radians(54.0)
        f = self._rigid_head
        if not f(lo) <= height <= f(hi):
            raise ValueError(f'panhead height {height} m outside the linkage range')
        th = lo + (hi - lo) * (height - f(lo)) / (f(hi) - f(lo))
        for _ in range(60):
            s = self.fk.solve(th, 1)
            err = s['g'][1] + self.geo.d3 - height
            if abs(err) < 1e-14:
                break
            th -= err / s['dg'][1]
        return th

    def _rigid_head(self, th):
        return self.fk.solve(th, 0)['g'][1] + self.geo.d3

    def gravity_moment(self, s) -> float:
        """``dV/dtheta`` of the frame bodies 1-3 (N m)."""
        m = self.m
        return G * (m[0] * s['dr1'][1] + m[1] * s['dr2'][1] + m[2] * s['dr3'][1])

    def frame_mass(self, s) -> tuple[float, float]:
        """Generalised mass of theta and its derivative ``d m / d theta``."""
        m, inn = self.m, self.inertia

        def dot(a, b):
            return a[0] * b[0] + a[1] * b[1]
        mf = (m[0] * dot(s['dr1'], s['dr1']) + inn[0]
              + m[1] * dot(s['dr2'], s['dr2']) + inn[1] * s['dphi2'] ** 2
              + m[2] * dot(s['dr3'], s['dr3']) + inn[2] * s['dphi3'] ** 2
              + m[3] * s['dg'][0] ** 2)
        dmf = 2.0 * (m[0] * dot(s['dr1'], s['ddr1'])
                     + m[1] * dot(s['dr2'], s['ddr2']) + inn[1] * s['dphi2'] * s['ddphi2']
                     + m[2] * dot(s['dr3'], s['ddr3']) + inn[2] * s['dphi3'] * s['ddphi3']
                     + m[3] * s['dg'][0] * s['ddg'][0])
        return mf, dmf

    def lift_force_for(self, height: float, contact_force: float) -> float:
        """Rope force f0 (N, negative lifts) holding ``contact_force`` at ``height``.

        Virtual work on the rigid linkage (head on its hinge): the same balance as the
        Lagrange-multiplier statics of eqs. (25)-(29), see :func:`statics_lu`.
        """
        th = self.theta_at_height(height)
        s = self.fk.solve(th, 1)
        return -(self.gravity_moment(s) + (self.m[3] * G + contact_force) * s['dg'][1]) \
            / self.geo.d6

    def stop_moment(self, theta: float, thetad: float) -> float:
        """Moment of the end stops on theta (N m): one-sided spring-damper, never pulling."""
        if theta < self.theta_lo:
            f = -self.k_stop * (theta - self.theta_lo) - self.c_stop * thetad
            return f if f > 0.0 else 0.0
        if theta > self.theta_hi:
            f = -self.k_stop * (theta - self.theta_hi) - self.c_stop * thetad
            return f if f < 0.0 else 0.0
        return 0.0

    # ------------------------------------------------------------------ Pantograph API
    @property
    def n_state(self) -> int:
        """Return 4 (reduced) or 24 (cartesian)."""
        return 4 if self.formulation == 'reduced' else 24

    def rhs(self, t, x, fc, fa):
        """Return dx/dt for contact force ``fc`` and extra rope pull ``fa``."""
        if self.formulation == 'reduced':
            return self._rhs_reduced(x, fc, fa)
        return self._rhs_cartesian(x, fc, fa)

    def _rhs_reduced(self, x, fc, fa):
        # Python floats: scalar math on numpy scalars is several times slower
        th, y4, thd, y4d = x.tolist() if isinstance(x, np.ndarray) else x
        mf, dmf, vp, hinge, gyd = self.terms(th)
        f1 = -self.k1 * (y4 - hinge - self.mu1) - self.c1 * (y4d - gyd * thd)
        q_th = (fa - self.f0) * self.d6 - self.c2 * thd - vp - f1 * gyd
        if th < self.theta_lo or th > self.theta_hi:
            q_th += self.stop_moment(th, thd)
        return np.array((thd, y4d, (q_th - 0.5 * dmf * thd * thd) / mf,
                         (f1 - fc) * self.inv_m4 - G))

    def cartesian_forces(self, q, qd, fc, fa) -> np.ndarray:
        """Generalised forces of eq. (22) (corrected, see module docstring) on bodies 1-4."""
        geo = self.geo
        Q = np.zeros(12)
        for i in range(4):
            Q[3 * i + 1] = -self.m[i] * G
        th = geo.phi0 - q[2]
        thd = -qd[2]
        # lifting moment +f0 d6 on phi1, arm damper, stops (theta = phi0 - phi1)
        Q[2] = (self.f0 - fa) * geo.d6 - self.c2 * qd[2] - self.stop_moment(th, thd)
        c3 = math.cos(q[8])
        rel = q[10] - q[7] - geo.l5 * math.sin(q[8]) - geo.d3 - self.mu1
        reld = qd[10] - qd[7] - geo.l5 * c3 * qd[8]
        f1 = -self.k1 * rel - self.c1 * reld
        Q[10] += f1 - fc
        Q[7] -= f1
        Q[8] -= f1 * geo.l5 * c3
        return Q

    def _rhs_cartesian(self, x, fc, fa):
        q, qd = x[:12], x[12:]
        phi, jac, gam = self.fast_constraints.evaluate(q, qd)
        Q = self.cartesian_forces(q, qd, fc, fa)
        kkt = self._kkt
        kkt[:12, 12:] = jac.T
        kkt[12:, :12] = jac
        # Baumgarte: gamma - 2 alpha Phi' - beta^2 Phi (scleronomic: Phi' = Phi_q q')
        rhs = np.concatenate([Q, gam - 2.0 * self.alpha * (jac @ qd) - self.beta ** 2 * phi])
        sol = np.linalg.solve(kkt, rhs)
        return np.concatenate([qd, sol[:12]])

    def head(self, x):
        """Return the panhead height relative to the working height, and its velocity."""
        if self.formulation == 'reduced':
            return float(x[1]) - self.working_height, float(x[3])
        return float(x[10]) - self.working_height, float(x[22])

    def reduced_of(self, x) -> np.ndarray:
        """Return ``(theta, y4, theta', y4')`` of a state of either formulation."""
        if self.formulation == 'reduced':
            return np.asarray(x[:4], dtype=float)
        return np.array([self.geo.phi0 - x[2], x[10], -x[14], x[22]])

    def cartesian_of(self, xr) -> np.ndarray:
        """Return the 24 Cartesian coordinates and velocities for ``(theta, y4, ...)``."""
        th, y4, thd, y4d = xr
        s = self.fk.solve(th, 1)
        q = np.array([s['r1'][0], s['r1'][1], s['phi1'], s['r2'][0], s['r2'][1], s['phi2'],
                      s['r3'][0], s['r3'][1], s['phi3'], s['g'][0], y4, 0.0])
        dq = np.array([s['dr1'][0], s['dr1'][1], s['dphi1'], s['dr2'][0], s['dr2'][1],
                       s['dphi2'], s['dr3'][0], s['dr3'][1], s['dphi3'], s['dg'][0], 0.0, 0.0])
        qd = dq * thd
        qd[10] = y4d
        return np.concatenate([q, qd])

    def state_from_reduced(self, xr) -> np.ndarray:
        """Return a state of this model's formulation from ``(theta, y4, theta', y4')``."""
        xr = np.asarray(xr, dtype=float)
        return xr.copy() if self.formulation == 'reduced' else self.cartesian_of(xr)

    def _cartesian_cached(self, x) -> np.ndarray:
        """Return the Cartesian state of ``x``, caching the last one (reduced form)."""
        if self.formulation == 'cartesian':
            return x
        key = tuple(x[:4].tolist()) if isinstance(x, np.ndarray) else tuple(x[:4])
        if self._cache_key != key:
            self._cache_key, self._cache_val = key, self.cartesian_of(key)
        return self._cache_val

    def positions(self, x):
        """Lift angle and every body's (x, y, phi), in the order of ``dof_names``."""
        xc = self._cartesian_cached(x)
        return np.concatenate(([self.geo.phi0 - xc[2]], xc[:12]))

    def velocities(self, x):
        """Rates of :meth:`positions`."""
        xc = self._cartesian_cached(x)
        return np.concatenate(([-xc[14]], xc[12:]))

    def project(self, x):
        """Project a Cartesian state onto the constraints (identity for ``reduced``).

        Minimum-norm Gauss-Newton on the positions, then the velocities onto
        ``Phi_q q' = 0``: the post-step projection that keeps the drift at rounding level.
        """
        if self.formulation == 'reduced':
            return x
        fast = self.fast_constraints
        q = np.array(x[:12], dtype=float)
        qd = np.array(x[12:], dtype=float)
        for _ in range(8):
            phi, jac, _ = fast.evaluate(q, qd)
            if np.max(np.abs(phi)) < 1e-14:
                break
            q -= jac.T @ np.linalg.solve(jac @ jac.T, phi)
        _, jac, _ = fast.evaluate(q, qd)
        qd -= jac.T @ np.linalg.solve(jac @ jac.T, jac @ qd)
        return np.concatenate([q, qd])

    def assembly_branch(self, x) -> float:
        """Return +1 or -1: which side of the line C0-B the push rod's upper end D lies.

        The reduced form stays on the branch of Table 2's assembly (+1 by construction of
        :class:`FrameKinematics`); the Cartesian form changes branch when the linkage is
        driven through its toggle (folds).
        """
        if self.formulation == 'reduced':
            return 1.0
        geo = self.geo
        c1, s1 = math.cos(x[2]), math.sin(x[2])
        bx, by = -geo.l1 * c1, -geo.l1 * s1
        c2, s2 = math.cos(x[5]), math.sin(x[5])
        dx, dy = -geo.d1 - geo.l2 * c2, -geo.d2 - geo.l2 * s2
        cx, cy = -geo.d1, -geo.d2
        cross = (bx - cx) * (dy - cy) - (by - cy) * (dx - cx)
        return float(np.sign(cross) * self.fk.branch_sign)

    def constraint_error(self, x) -> float:
        """Largest |Phi| (m or rad) of a Cartesian state (0 for ``reduced``)."""
        if self.formulation == 'reduced':
            return 0.0
        return float(np.max(np.abs(self.fast_constraints.evaluate(x[:12], x[12:])[0])))

    def static_reduced(self, wire_height: float, contact_stiffness: float,
                       f0: float | None = None) -> np.ndarray:
        """Equilibrium ``(theta, y4, 0, 0)`` with the head on a wire at ``wire_height``."""
        f0 = self.f0 if f0 is None else f0
        geo, k1, kc = self.geo, self.k1, contact_stiffness
        yw = self.working_height + wire_height
        # start at the nominal static force; the contact is taken as bilateral during the
        # iteration (a constant-force frame alone has negative stiffness) and checked after
        y4 = yw + (self.static_force or 100.0) / kc
        th = self.theta_at_height(y4 + (self.static_force or 100.0) / k1)
        for _ in range(50):
            s = self.fk.solve(th)
            gy, gyd, gydd = s['g'][1], s['dg'][1], s['ddg'][1]
            f1 = -k1 * (y4 - gy - geo.d3 - self.mu1)
            fc = kc * (y4 - yw)
            dfc = kc
            r1 = f1 - fc - self.m[3] * G
            vpp = G * (self.m[0] * s['ddr1'][1] + self.m[1] * s['ddr2'][1]
                       + self.m[2] * s['ddr3'][1])
            r2 = -f0 * geo.d6 - self.gravity_moment(s) - f1 * gyd + self.stop_moment(th, 0.0)
            j = np.array([[k1 * gyd, -k1 - dfc],
                          [-vpp - k1 * gyd * gyd - f1 * gydd, k1 * gyd]])
            d = np.linalg.solve(j, [-r1, -r2])
            th += d[0]
            y4 += d[1]
            if abs(d[0]) < 1e-13 and abs(d[1]) < 1e-13:
                break
        else:
            raise RuntimeError('static equilibrium did not converge')
        if y4 < yw:
            raise RuntimeError(f'lift force {f0:.0f} N does not reach the wire at '
                               f'{wire_height:+.3f} m (the head would hang below it)')
        return np.array([th, y4, 0.0, 0.0])

    def static_state(self, wire_height, contact_stiffness):
        """Return the equilibrium state pressed against a wire at ``wire_height`` (m)."""
        return self.state_from_reduced(self.static_reduced(wire_height, contact_stiffness))

    def linear_mck(self):
        """Return None: the model is nonlinear (see :meth:`linearise`).

        A non-None value would make the simulator's exact linear stepper treat the
        state as linear coordinates.
        """
        return None

    def linearise(self):
        """Return M, C, K linearised about the working-height equilibrium.

        Coordinates ``(theta, y4)``, the order of the reduced state (so the head is
        ``e_h = (0, 1)``); central differences of the reduced equations. The contact
        force is held at the static force, so the stiffness is the pantograph's own,
        including the negative stiffness of the constant-force lift drive.
        """
        fc = self.static_force or 0.0
        xr0 = self._equilibrium_constant_force(fc)
        h = 1e-6
        k = np.zeros((2, 2))
        c = np.zeros((2, 2))
        mmat = np.diag([self.frame_mass(self.fk.solve(xr0[0]))[0], self.m[3]])
        for col in range(2):
            for target, off in ((k, 0), (c, 2)):
                xp, xm = xr0.copy(), xr0.copy()
                xp[col + off] += h
                xm[col + off] -= h
                acc = (self._rhs_reduced(xp, fc, 0.0) - self._rhs_reduced(xm, fc, 0.0))[2:]
                target[:, col] = -mmat @ acc / (2.0 * h)
        return mmat, c, k

    def _equilibrium_constant_force(self, fc: float) -> np.ndarray:
        th = self.theta_work
        for _ in range(50):
            s = self.fk.solve(th)
            f1 = self.m[3] * G + fc
            r = -self.f0 * self.geo.d6 - self.gravity_moment(s) - f1 * s['dg'][1]
            vpp = G * (self.m[0] * s['ddr1'][1] + self.m[1] * s['ddr2'][1]
                       + self.m[2] * s['ddr3'][1])
            dr = -vpp - f1 * s['ddg'][1]
            th -= r / dr
            if abs(r) < 1e-9:
                break
        s = self.fk.solve(th, 0)
        # f1 = -k1 (y4 - gy - d3 - mu1) = m4 g + fc
        y4 = s['g'][1] + self.geo.d3 + self.mu1 - (self.m[3] * G + fc) / self.k1
        return np.array([th, y4, 0.0, 0.0])
