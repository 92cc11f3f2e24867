"""Planar Cartesian multibody machinery for the metro pantograph of paper 000.

Paper: "Research on the Dynamic Characteristics of Pantographs Based on Cartesian
Coordinates" (/work/shared/seeds/000_b749e3bf698e8125.txt).

Two independent descriptions of the same linkage live here:

* :class:`CartesianSystem`: every body has ``(x, y, phi)``; revolute joints, component
  and angle constraints give the constraint vector ``Phi(q, t)`` (eqs. 3-10 and 15-19),
  its Jacobian ``Phi_q``, the velocity right-hand side ``nu = -Phi_t`` and the
  acceleration right-hand side ``gamma`` (eq. 21 without its stabilisation terms).
  It serves the kinematics (Newton-Raphson on eqs. 9-10), the statics (eqs. 25-29) and
  the first-kind Lagrange dynamics (eqs. 13-14).
* :class:`FrameKinematics`: the exact closed-form position, velocity and acceleration
  solution of the frame (bodies 1-3 and the panhead's horizontal position) as a
  function of the lift angle ``theta = phi0 - phi1`` in scalar arithmetic, for the
  real-time reduced (coordinate-partitioned) form in :mod:`.multibody`.

Body numbering and points follow Table 1 and eq. (9): 1 lower arm (pivot at the
origin, point ``(l1/2, 0)``), 2 push rod (ground pivot ``(-d1, -d2)`` at its point
``(l2/2, 0)``), 3 upper frame (joins the push rod at ``(-l3-l4, -d4)`` and the lower arm
at ``(-l4, -d5)``; panhead hinge point g at ``(l5, 0)``), 4 panhead (point p at
``(0, -d3)``), 5 the contact/exciter body of the statics and the sweep.

Reading of the paper (NOTES.md, "000"): the unlabelled middle column of Table 2 is
l2, l5, d3, d6; phi0 = 360 deg; lifting turns the lower arm the other way from the
printed eq. (10), i.e. ``phi1 = phi0 - omega t``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

G = 9.81  # m/s^2


@dataclass(frozen=True)
class Geometry:
    """Table 2 of paper 000, in metres and radians."""

    l1: float
    l2: float
    l3: float
    l4: float
    l5: float
    d1: float
    d2: float
    d3: float
    d4: float
    d5: float
    d6: float
    phi0: float


@dataclass(frozen=True)
class Inertia:
    """Table 3 of paper 000: masses (kg) and centroidal inertias (kg m^2) of bodies 1-5."""

    m: tuple[float, float, float, float, float]
    inertia: tuple[float, float, float, float, float]


def rot(phi: float) -> np.ndarray:
    """Return the direction cosine matrix of eq. (8)."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _perp(v):
    return np.array([-v[1], v[0]])


# --------------------------------------------------------------------------------------
# Constraint elements. Each knows its number of rows and fills Phi, Phi_q, nu, gamma.
# Bodies are 0-based indices into q = (x0, y0, phi0, x1, y1, phi1, ...).
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Revolute:
    """``r_i + A_i rho_i - (r_j + A_j rho_j) - offset = 0`` (j = None: a ground point).

    ``rows`` selects components: (0, 1) a full revolute, (0,) its x part only (eq. 15).
    ``offset`` is the ground point for a ground joint.
    """

    i: int
    rho_i: tuple[float, float]
    j: int | None = None
    rho_j: tuple[float, float] = (0.0, 0.0)
    offset: tuple[float, float] = (0.0, 0.0)
    rows: tuple[int, ...] = (0, 1)
    label: str = ''

    @property
    def n(self) -> int:
        """Return the number of constraint rows."""
        return len(self.rows)

    def _point(self, q, b, rho):
        a = rot(q[3 * b + 2]) @ np.asarray(rho)
        return q[3 * b:3 * b + 2] + a, a

    def fill(self, q, qd, t, phi, jac, nu, gam):
        """Write this element's rows of Phi, Phi_q, nu and gamma."""
        pi, ai = self._point(q, self.i, self.rho_i)
        d = pi - np.asarray(self.offset)
        g = ai * qd[3 * self.i + 2] ** 2
        if self.j is not None:
            pj, aj = self._point(q, self.j, self.rho_j)
            d = d - pj
            g = g - aj * qd[3 * self.j + 2] ** 2
        for r, comp in enumerate(self.rows):
            phi[r] = d[comp]
            jac[r, 3 * self.i + comp] = 1.0
            jac[r, 3 * self.i + 2] = _perp(ai)[comp]
            if self.j is not None:
                jac[r, 3 * self.j + comp] -= 1.0
                jac[r, 3 * self.j + 2] -= _perp(aj)[comp]
            nu[r] = 0.0
            gam[r] = g[comp]


@dataclass(frozen=True)
class Coordinate:
    """``sum_k c_k q[idx_k] - value(t) = 0`` with ``value(t) = v0 + v1 t`` or a callable."""

    terms: tuple[tuple[int, float], ...]
    v0: float = 0.0
    v1: float = 0.0
    func: object = None  # callable t -> (value, rate, second rate)
    label: str = ''

    @property
    def n(self) -> int:
        """Return the number of constraint rows."""
        return 1

    def fill(self, q, qd, t, phi, jac, nu, gam):
        """Write this element's row of Phi, Phi_q, nu and gamma."""
        if self.func is not None:
            val, rate, acc = self.func(t)
        else:
            val, rate, acc = self.v0 + self.v1 * t, self.v1, 0.0
        phi[0] = sum(c * q[k] for k, c in self.terms) - val
        for k, c in self.terms:
            jac[0, k] = c
        nu[0] = rate
        gam[0] = acc


class CartesianSystem:
    """A planar multibody system in absolute coordinates with holonomic constraints."""

    def __init__(self, n_bodies: int, constraints: list):
        self.n_bodies = n_bodies
        self.nq = 3 * n_bodies
        self.constraints = list(constraints)
        self.m = sum(c.n for c in self.constraints)

    def evaluate(self, q, qd=None, t=0.0):
        """Return ``Phi, Phi_q, nu, gamma`` (gamma without stabilisation)."""
        q = np.asarray(q, dtype=float)
        qd = np.zeros(self.nq) if qd is None else np.asarray(qd, dtype=float)
        phi = np.zeros(self.m)
        jac = np.zeros((self.m, self.nq))
        nu = np.zeros(self.m)
        gam = np.zeros(self.m)
        r = 0
        for c in self.constraints:
            n = c.n
            c.fill(q, qd, t, phi[r:r + n], jac[r:r + n], nu[r:r + n], gam[r:r + n])
            r += n
        return phi, jac, nu, gam

    def labels(self) -> list[str]:
        """Return one label per constraint row."""
        out = []
        for c in self.constraints:
            out.extend([c.label] if c.n == 1 else [f'{c.label}.{"xy"[k]}' for k in c.rows])
        return out

    def solve_positions(self, q0, t=0.0, tol=1e-13, max_iter=50) -> np.ndarray:
        """Newton-Raphson on ``Phi(q, t) = 0`` (square), or minimum-norm Gauss-Newton."""
        q = np.array(q0, dtype=float)
        for _ in range(max_iter):
            phi, jac, _, _ = self.evaluate(q, None, t)
            if np.max(np.abs(phi)) < tol:
                return q
            if self.m == self.nq:
                dq = np.linalg.solve(jac, -phi)
            else:
                dq = -jac.T @ np.linalg.solve(jac @ jac.T, phi)
            q += dq
        phi = self.evaluate(q, None, t)[0]
        if np.max(np.abs(phi)) > 1e3 * tol:
            raise RuntimeError(f'constraints do not assemble: |Phi| = {np.max(np.abs(phi)):.3g}')
        return q

    def solve_velocities(self, q, t=0.0) -> np.ndarray:
        """Solve ``Phi_q qd = nu`` (square system)."""
        _, jac, nu, _ = self.evaluate(q, None, t)
        return np.linalg.solve(jac, nu)

    def solve_accelerations(self, q, qd, t=0.0) -> np.ndarray:
        """Solve ``Phi_q qdd = gamma`` (square system)."""
        _, jac, _, gam = self.evaluate(q, qd, t)
        return np.linalg.solve(jac, gam)

    def project(self, q, qd, t=0.0, tol=1e-13):
        """Return ``(q, qd)`` moved onto ``Phi = 0`` and ``Phi_q qd = nu`` (minimum norm)."""
        q = np.array(q, dtype=float)
        for _ in range(10):
            phi, jac, nu, _ = self.evaluate(q, None, t)
            if np.max(np.abs(phi)) < tol:
                break
            q -= jac.T @ np.linalg.solve(jac @ jac.T, phi)
        _, jac, nu, _ = self.evaluate(q, None, t)
        qd = np.asarray(qd, dtype=float)
        qd = qd - jac.T @ np.linalg.solve(jac @ jac.T, jac @ qd - nu)
        return q, qd


# --------------------------------------------------------------------------------------
# The pantograph's constraint sets
# --------------------------------------------------------------------------------------

def frame_joints(geo: Geometry) -> list:
    """Eq. (9) rows 1-8: the joints J1-J4 of Table 1 (bodies 0-2 here)."""
    return [
        Revolute(0, (geo.l1 / 2, 0.0), label='J1'),
        Revolute(1, (geo.l2 / 2, 0.0), offset=(-geo.d1, -geo.d2), label='J2'),
        Revolute(1, (-geo.l2 / 2, 0.0), 2, (-geo.l3 - geo.l4, -geo.d4), label='J3'),
        Revolute(0, (-geo.l1 / 2, 0.0), 2, (-geo.l4, -geo.d5), label='J4'),
    ]


def kinematic_system(geo: Geometry, omega: float) -> CartesianSystem:
    """Four bodies, eqs. (9) and (10): 12 equations, 12 unknowns.

    The driving constraint turns the lower arm as ``phi1 = phi0 - omega t`` (the lifting
    direction, NOTES.md), for ``omega`` in rad/s.
    """
    cons = frame_joints(geo) + [
        # J5 (eq. 6): g on the upper frame = p on the panhead
        Revolute(2, (geo.l5, 0.0), 3, (0.0, -geo.d3), label='J5'),
        Coordinate(((11, 1.0),), label='phi4'),                      # eq. (7)
        Coordinate(((2, 1.0),), v0=geo.phi0, v1=-omega, label='drive'),  # eq. (10)
    ]
    return CartesianSystem(4, cons)


def dynamic_system(geo: Geometry) -> CartesianSystem:
    """Four bodies for free lifting: J1-J4, the x part of J5 (eq. 15), phi4 = 0: 2 DOF."""
    cons = frame_joints(geo) + [
        Revolute(2, (geo.l5, 0.0), 3, (0.0, -geo.d3), rows=(0,), label='J5'),
        Coordinate(((11, 1.0),), label='phi4'),
    ]
    return CartesianSystem(4, cons)


def static_system(geo: Geometry, mu0: float, ys: float) -> tuple[CartesianSystem, int]:
    """Return the five-body system with the force elements rigid (Fig. 4).

    Also returns the row of the driving constraint ``y5 = ys`` (eq. 18), whose
    multiplier is the contact force. Rigid suspension: the full J5; rigid contact
    element: ``y5 - y4 = mu0``.
    """
    cons = frame_joints(geo) + [
        Revolute(2, (geo.l5, 0.0), 3, (0.0, -geo.d3), label='J5'),
        Coordinate(((11, 1.0),), label='phi4'),
        Coordinate(((12, 1.0), (9, -1.0)), label='x5-x4'),           # eq. (16)
        Coordinate(((14, 1.0),), label='phi5'),                      # eq. (17)
        Coordinate(((13, 1.0), (10, -1.0)), v0=mu0, label='y5-y4'),  # rigid contact element
        Coordinate(((13, 1.0),), v0=ys, label='drive'),              # eq. (18)
    ]
    sys_ = CartesianSystem(5, cons)
    return sys_, sys_.m - 1


def assembled_guess(geo: Geometry, n_bodies: int = 4, theta: float = 0.0) -> np.ndarray:
    """Closed-form assembly (from :class:`FrameKinematics`) as a Newton starting point."""
    fk = FrameKinematics(geo)
    s = fk.solve(theta)
    q = np.zeros(3 * n_bodies)
    q[0:3] = s['r1'][0], s['r1'][1], s['phi1']
    q[3:6] = s['r2'][0], s['r2'][1], s['phi2']
    q[6:9] = s['r3'][0], s['r3'][1], s['phi3']
    q[9:12] = s['g'][0], s['g'][1] + geo.d3, 0.0
    if n_bodies > 4:
        q[12:15] = q[9], q[10], 0.0
    return q


# --------------------------------------------------------------------------------------
# Exact closed-form frame kinematics in scalar arithmetic (the reduced form's core)
# --------------------------------------------------------------------------------------

class FrameKinematics:
    """Positions and first/second derivatives of the frame with respect to ``theta``.

    ``theta = phi0 - phi1`` is the lift angle. The elbow B (lower arm end) and the push
    rod's ground pivot C0 fix the push rod's upper end D on two circles: ``|D - C0| = l2``
    and ``|D - B| = |rho_D - rho_B|`` on the upper frame; the branch is the one that
    assembles at ``theta = 0`` with Table 2. Derivatives come from the differentiated
    loop-closure equations (2 x 2, Cramer), so they are exact, not finite differences.
    """

    def __init__(self, geo: Geometry):
        self.geo = geo
        self.c0 = (-geo.d1, -geo.d2)
        # upper-frame vector from J4 (rho_B) to J3 (rho_D) in body coordinates
        self.ex = -geo.l3
        self.ey = -(geo.d4 - geo.d5)
        self.a = math.hypot(self.ex, self.ey)
        self.alpha = math.atan2(self.ey, self.ex)
        # branch: sign of the cross product (B - C0) x (D - C0) at theta = 0
        self.branch = 1.0
        p0 = self._positions(0.0, 1.0)
        p1 = self._positions(0.0, -1.0)
        # the assembly of NOTES.md: push rod about -4.2 deg
        self.branch = 1.0 if abs(_wrap(p0[1])) < abs(_wrap(p1[1])) else -1.0
        # sign of (B - C0) x (D - C0) on this branch, to recognise a change of branch
        _, _, _, bx, by, px, py = self._positions(0.0, self.branch)
        cross = (bx - self.c0[0]) * (py - self.c0[1]) - (by - self.c0[1]) * (px - self.c0[0])
        self.branch_sign = 1.0 if cross > 0 else -1.0

    def _positions(self, theta, branch):
        geo = self.geo
        phi1 = geo.phi0 - theta
        bx, by = -geo.l1 * math.cos(phi1), -geo.l1 * math.sin(phi1)
        cx, cy = self.c0
        dx, dy = bx - cx, by - cy
        dist2 = dx * dx + dy * dy
        dist = math.sqrt(dist2)
        # circle-circle intersection: centre C0 radius l2, centre B radius a
        along = (geo.l2 * geo.l2 - self.a * self.a + dist2) / (2.0 * dist)
        h2 = geo.l2 * geo.l2 - along * along
        if h2 < 0.0:
            raise ValueError(f'linkage does not assemble at theta = {math.degrees(theta):.2f} deg')
        h = branch * math.sqrt(h2)
        ux, uy = dx / dist, dy / dist
        px, py = cx + along * ux - h * uy, cy + along * uy + h * ux
        phi2 = math.atan2(cy - py, cx - px)
        phi3 = math.atan2(py - by, px - bx) - self.alpha
        return phi1, phi2, phi3, bx, by, px, py

    def solve(self, theta: float, order: int = 2) -> dict:
        """Return positions and ``d/dtheta``, ``d2/dtheta2`` of every body (dict of floats).

        Keys: phi1..3 with dphi*, ddphi*; r1..3, g (points as (x, y) tuples) with
        dr*, ddr*, dg, ddg.
        """
        phi1, phi2, phi3, bx, by, px, py = self._positions(theta, self.branch)
        trig = (math.cos(phi1), math.sin(phi1), math.cos(phi2), math.sin(phi2),
                math.cos(phi3), math.sin(phi3))
        out, a3b = self._points(phi1, phi2, phi3, bx, by, px, py, trig)
        if order < 1:
            return out
        w = (px - bx, py - by)   # the vector B -> D
        rates, loop = self._rates(trig, a3b, w)
        out.update(rates)
        if order < 2:
            return out
        out.update(self._accelerations(trig, a3b, w, loop))
        return out

    def _points(self, phi1, phi2, phi3, bx, by, px, py, trig) -> tuple[dict, tuple]:
        """Return the bodies' positions and A3 rho_B (the panhead's pivot vector)."""
        geo = self.geo
        c1, s1, c2, s2, c3, s3 = trig
        # body-fixed vectors turned into the inertial frame
        # r1 = A1 (-l1/2, 0); r2 = C0 + A2 (-l2/2, 0); r3 = B - A3 rho_B; g = r3 + A3 (l5, 0)
        h1 = 0.5 * geo.l1
        h2 = 0.5 * geo.l2
        rbx, rby = -geo.l4, -geo.d5
        a3bx, a3by = c3 * rbx - s3 * rby, s3 * rbx + c3 * rby
        r1 = (-h1 * c1, -h1 * s1)
        r2 = (self.c0[0] - h2 * c2, self.c0[1] - h2 * s2)
        r3 = (bx - a3bx, by - a3by)
        g = (r3[0] + geo.l5 * c3, r3[1] + geo.l5 * s3)
        out = {'phi1': phi1, 'phi2': phi2, 'phi3': phi3, 'r1': r1, 'r2': r2, 'r3': r3,
               'g': g, 'B': (bx, by), 'D': (px, py)}
        return out, (a3bx, a3by)

    def _rates(self, trig, a3b, w) -> tuple[dict, tuple]:
        """Return the first derivatives and the loop's 2 x 2 system with its rates."""
        geo = self.geo
        c1, s1, c2, s2, c3, s3 = trig
        a3bx, a3by = a3b
        h1 = 0.5 * geo.l1
        h2 = 0.5 * geo.l2
        # first derivatives: phi1' = -1
        w1 = -1.0
        # B' = -l1 u'(phi1) phi1' with u' = (-s, c)
        bdx, bdy = geo.l1 * s1 * w1, -geo.l1 * c1 * w1
        # loop: D = C0 - l2 u(phi2) = B + w, w = A3 e (vector B -> D)
        wx, wy = w
        # -l2 u'(phi2) phi2' - perp(w) phi3' = B'
        a11, a21 = geo.l2 * s2, -geo.l2 * c2     # column of phi2'
        a12, a22 = wy, -wx                        # column of phi3' (-perp(w) = (wy, -wx))
        det = a11 * a22 - a12 * a21
        w2 = (bdx * a22 - a12 * bdy) / det
        w3 = (a11 * bdy - a21 * bdx) / det
        # points: P' = perp(A rho) phi'
        dr1 = (h1 * s1 * w1, -h1 * c1 * w1)
        dr2 = (h2 * s2 * w2, -h2 * c2 * w2)
        dr3 = (bdx + a3by * w3, bdy - a3bx * w3)
        ga_x, ga_y = geo.l5 * c3, geo.l5 * s3
        dg = (dr3[0] - ga_y * w3, dr3[1] + ga_x * w3)
        rates = dict(dphi1=w1, dphi2=w2, dphi3=w3, dr1=dr1, dr2=dr2, dr3=dr3, dg=dg,
                     dB=(bdx, bdy))
        return rates, (w1, w2, w3, a11, a12, a21, a22, det)

    def _accelerations(self, trig, a3b, w, loop) -> dict:
        """Return the second derivatives (phi1'' = 0) from the loop's system."""
        geo = self.geo
        c1, s1, c2, s2, c3, s3 = trig
        a3bx, a3by = a3b
        wx, wy = w
        w1, w2, w3, a11, a12, a21, a22, det = loop
        h1 = 0.5 * geo.l1
        h2 = 0.5 * geo.l2
        ga_x, ga_y = geo.l5 * c3, geo.l5 * s3
        # B'' = l1 u(phi1) phi1'^2
        bddx, bddy = geo.l1 * c1 * w1 * w1, geo.l1 * s1 * w1 * w1
        # -l2 u' phi2'' - perp(w) phi3'' = B'' - w phi3'^2 - l2 u(phi2) phi2'^2
        rx = bddx - wx * w3 * w3 - geo.l2 * c2 * w2 * w2
        ry = bddy - wy * w3 * w3 - geo.l2 * s2 * w2 * w2
        z2 = (rx * a22 - a12 * ry) / det
        z3 = (a11 * ry - a21 * rx) / det
        # P'' = perp(A rho) phi'' - A rho phi'^2 (rho about the body's rotation point)
        ddr1 = (h1 * c1 * w1 * w1, h1 * s1 * w1 * w1)
        ddr2 = (h2 * s2 * z2 + h2 * c2 * w2 * w2, -h2 * c2 * z2 + h2 * s2 * w2 * w2)
        # r3 = B - A3 rho_B: r3'' = B'' - perp(A3 rho_B) phi3'' + A3 rho_B phi3'^2
        ddr3 = (bddx + a3by * z3 + a3bx * w3 * w3, bddy - a3bx * z3 + a3by * w3 * w3)
        ddg = (ddr3[0] - ga_y * z3 - ga_x * w3 * w3, ddr3[1] + ga_x * z3 - ga_y * w3 * w3)
        return dict(ddphi1=0.0, ddphi2=z2, ddphi3=z3, ddr1=ddr1, ddr2=ddr2, ddr3=ddr3,
                    ddg=ddg)


class DynamicConstraints:
    """:func:`dynamic_system`'s ``Phi, Phi_q, gamma`` written out for speed (tested equal).

    Rows: J1 (2), J2 (2), J3 (2), J4 (2), the x part of J5, phi4 = 0. Scleronomic, so
    ``nu = 0``. Returns views of preallocated arrays: copy them to keep them.
    """

    def __init__(self, geo: Geometry):
        self.h1, self.h2 = 0.5 * geo.l1, 0.5 * geo.l2
        self.c0 = (-geo.d1, -geo.d2)
        self.re = (-geo.l3 - geo.l4, -geo.d4)
        self.rb = (-geo.l4, -geo.d5)
        self.l5, self.d3 = geo.l5, geo.d3
        self.phi = np.zeros(10)
        self.jac = np.zeros((10, 12))
        self.gam = np.zeros(10)
        j = self.jac
        j[0, 0] = j[1, 1] = 1.0                 # J1: r1
        j[2, 3] = j[3, 4] = 1.0                 # J2: r2
        j[4, 3] = j[5, 4] = 1.0                 # J3: r2 - r3
        j[4, 6] = j[5, 7] = -1.0
        j[6, 0] = j[7, 1] = 1.0                 # J4: r1 - r3
        j[6, 6] = j[7, 7] = -1.0
        j[8, 6], j[8, 9] = 1.0, -1.0            # J5 x: x3 - x4
        j[9, 11] = 1.0                          # phi4

    def evaluate(self, q, qd):
        """Return ``Phi, Phi_q, gamma`` at ``(q, qd)``."""
        x1, y1, p1, x2, y2, p2, x3, y3, p3, x4, _, p4 = q.tolist()
        w1, w2, w3, w4 = qd[2], qd[5], qd[8], qd[11]
        cos, sin = math.cos, math.sin
        c1, s1, c2, s2 = cos(p1), sin(p1), cos(p2), sin(p2)
        c3, s3, c4, s4 = cos(p3), sin(p3), cos(p4), sin(p4)
        h1, h2 = self.h1, self.h2
        ex, ey = c3 * self.re[0] - s3 * self.re[1], s3 * self.re[0] + c3 * self.re[1]
        bx, by = c3 * self.rb[0] - s3 * self.rb[1], s3 * self.rb[0] + c3 * self.rb[1]
        gx, gy = self.l5 * c3, self.l5 * s3
        px = self.d3 * s4            # A4 (0, -d3) = (d3 s4, -d3 c4)
        phi, j, gam = self.phi, self.jac, self.gam
        phi[0], phi[1] = x1 + h1 * c1, y1 + h1 * s1
        phi[2], phi[3] = x2 + h2 * c2 - self.c0[0], y2 + h2 * s2 - self.c0[1]
        phi[4], phi[5] = x2 - h2 * c2 - x3 - ex, y2 - h2 * s2 - y3 - ey
        phi[6], phi[7] = x1 - h1 * c1 - x3 - bx, y1 - h1 * s1 - y3 - by
        phi[8] = x3 + gx - x4 - px
        phi[9] = p4
        j[0, 2], j[1, 2] = -h1 * s1, h1 * c1
        j[2, 5], j[3, 5] = -h2 * s2, h2 * c2
        j[4, 5], j[5, 5] = h2 * s2, -h2 * c2
        j[4, 8], j[5, 8] = ey, -ex
        j[6, 2], j[7, 2] = h1 * s1, -h1 * c1
        j[6, 8], j[7, 8] = by, -bx
        j[8, 8] = -gy
        j[8, 11] = -self.d3 * c4
        gam[0], gam[1] = h1 * c1 * w1 * w1, h1 * s1 * w1 * w1
        gam[2], gam[3] = h2 * c2 * w2 * w2, h2 * s2 * w2 * w2
        gam[4] = -h2 * c2 * w2 * w2 - ex * w3 * w3
        gam[5] = -h2 * s2 * w2 * w2 - ey * w3 * w3
        gam[6] = -h1 * c1 * w1 * w1 - bx * w3 * w3
        gam[7] = -h1 * s1 * w1 * w1 - by * w3 * w3
        gam[8] = gx * w3 * w3 - px * w4 * w4
        gam[9] = 0.0
        return phi, j, gam


class FrameTerms:
    """The reduced equation's coefficients at one lift angle, fused for speed.

    Same mathematics as :meth:`FrameKinematics.solve` (tested equal), with only what
    the equation of motion needs: generalised mass ``m(theta)``, ``dm/dtheta``, the
    gravity moment ``dV/dtheta`` of bodies 1-3, and the panhead hinge's height
    ``g_y + d3`` with its slope ``dg_y/dtheta``.
    """

    def __init__(self, fk: FrameKinematics, masses, inertias):
        geo = fk.geo
        self.fk = fk
        self.c = (geo.phi0, geo.l1, geo.l2, fk.c0[0], fk.c0[1], fk.a, fk.alpha, fk.branch,
                  0.5 * geo.l1, 0.5 * geo.l2, -geo.l4, -geo.d5, geo.l5, geo.d3)
        self.mi = (masses[0], masses[1], masses[2], masses[3], inertias[0], inertias[1],
                   inertias[2])

    def __call__(self, theta: float):
        """Return ``(m, dm/dtheta, dV/dtheta, g_y + d3, dg_y/dtheta)``."""
        (phi0, l1, l2, cx, cy, a, alpha, branch, h1, h2, rbx, rby, l5, d3) = self.c
        m1, m2, m3, m4, i1, i2, i3 = self.mi
        cos, sin, sqrt = math.cos, math.sin, math.sqrt
        phi1 = phi0 - theta
        c1, s1 = cos(phi1), sin(phi1)
        bx, by = -l1 * c1, -l1 * s1
        dx, dy = bx - cx, by - cy
        dist2 = dx * dx + dy * dy
        dist = sqrt(dist2)
        along = (l2 * l2 - a * a + dist2) / (2.0 * dist)
        hh = l2 * l2 - along * along
        if hh < 0.0:
            raise ValueError(f'linkage does not assemble at theta = {math.degrees(theta):.2f} '
                             f'deg')
        h = branch * sqrt(hh)
        ux, uy = dx / dist, dy / dist
        px, py = cx + along * ux - h * uy, cy + along * uy + h * ux
        wx, wy = px - bx, py - by
        c2, s2 = (cx - px) / l2, (cy - py) / l2
        phi3 = math.atan2(wy, wx) - alpha
        c3, s3 = cos(phi3), sin(phi3)
        a3bx, a3by = c3 * rbx - s3 * rby, s3 * rbx + c3 * rby
        # first derivatives (phi1' = -1)
        bdx, bdy = -l1 * s1, l1 * c1
        a11, a21 = l2 * s2, -l2 * c2
        det = a11 * -wx - wy * a21
        w2 = (bdx * -wx - wy * bdy) / det
        w3 = (a11 * bdy - a21 * bdx) / det
        r1x, r1y = -h1 * s1, h1 * c1
        r2x, r2y = h2 * s2 * w2, -h2 * c2 * w2
        r3x, r3y = bdx + a3by * w3, bdy - a3bx * w3
        gax, gay = l5 * c3, l5 * s3
        gx, gy = r3x - gay * w3, r3y + gax * w3
        # second derivatives
        bddx, bddy = l1 * c1, l1 * s1
        rx = bddx - wx * w3 * w3 - l2 * c2 * w2 * w2
        ry = bddy - wy * w3 * w3 - l2 * s2 * w2 * w2
        z2 = (rx * -wx - wy * ry) / det
        z3 = (a11 * ry - a21 * rx) / det
        q1x, q1y = h1 * c1, h1 * s1
        q2x, q2y = h2 * s2 * z2 + h2 * c2 * w2 * w2, -h2 * c2 * z2 + h2 * s2 * w2 * w2
        q3x = bddx + a3by * z3 + a3bx * w3 * w3
        q3y = bddy - a3bx * z3 + a3by * w3 * w3
        qgx = q3x - gay * z3 - gax * w3 * w3
        mass = (m1 * (r1x * r1x + r1y * r1y) + i1 + m2 * (r2x * r2x + r2y * r2y)
                + i2 * w2 * w2 + m3 * (r3x * r3x + r3y * r3y) + i3 * w3 * w3 + m4 * gx * gx)
        dmass = 2.0 * (m1 * (r1x * q1x + r1y * q1y) + m2 * (r2x * q2x + r2y * q2y)
                       + i2 * w2 * z2 + m3 * (r3x * q3x + r3y * q3y) + i3 * w3 * z3
                       + m4 * gx * qgx)
        vp = G * (m1 * r1y + m2 * r2y + m3 * r3y)
        hinge = by - a3by + gay + d3
        return mass, dmass, vp, hinge, gy


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


