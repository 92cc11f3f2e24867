"""Two-coordinate model of the 160EC pantograph (003_81661b13220cdf9d.txt, eqs. 2-4 and 10).

Eq. (4) in the lower-arm angle alpha and the panhead coordinate y, read as a frame of
one degree of freedom, ``h(alpha) = 2 L sin(alpha)``, with the head on a suspension
spring (``Ja = Jf + M6 h'^2``, ``ky = M6 h'``, ``ha = Ja'/2``, ``hy = M6 h''``, K7 = 1/ks).
The paper gives no lengths, masses or inertias: the stated assumptions (equal slender
arms, 004's masses and springs at the working angle alpha0 = 0.620 rad, the Fig. 8 drive
torque taken linear, L from the static balance) are in ``ec160_lagrange.yaml`` and
docs/models.md. ``form='kane'`` evaluates the same dynamics by Kane's method (eq. 10),
a check of the Lagrange coefficients. Heights are displacements from the working
position; ``fc`` acts down on the head, ``fa`` up on the frame top.

Optionally the lower arm has stroke ends (config ``stroke_end``, an assumption of this
project, not in 003): stiff damped one-sided stops on ``alpha``, a rest where the frame
is housed and a stop below the toggle at ``alpha = pi/2`` (where h' = 0), so a
sustained command cannot turn the arm through the roof or over the toggle.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from panto_ros.physics.pantograph.base import Pantograph
from panto_ros.physics.pantograph.stroke import (
    checked_stroke_end,
    one_sided_stop,
    read_stroke_end,
)
from panto_ros.physics.params import ConfigError, ParamReader

G = 9.81  # m/s^2


class DriveTorque:
    """Piecewise-linear drive torque T(alpha) on the lower arm, extrapolated linearly."""

    def __init__(self, angles, torques):
        self.a = np.asarray(angles, dtype=float)
        self.t = np.asarray(torques, dtype=float)
        if self.a.size < 2 or self.a.size != self.t.size:
            raise ValueError('drive torque needs at least two (angle, torque) points')
        if np.any(np.diff(self.a) <= 0):
            raise ValueError('drive torque angles must increase')
        self._slopes = np.diff(self.t) / np.diff(self.a)
        self._a = [float(v) for v in self.a]
        self._t = [float(v) for v in self.t]
        self._s = [float(v) for v in self._slopes]

    def _segment(self, alpha: float) -> int:
        a = self._a
        i = 0
        n = len(a) - 2
        while i < n and alpha > a[i + 1]:
            i += 1
        return i

    def __call__(self, alpha: float) -> float:
        """Torque (N m) at ``alpha`` (rad)."""
        i = self._segment(alpha)
        return self._t[i] + self._s[i] * (alpha - self._a[i])

    def slope(self, alpha: float) -> float:
        """dT/dalpha (N m/rad) at ``alpha``."""
        return self._s[self._segment(alpha)]


class LagrangePantograph(Pantograph):
    """The 160EC in (alpha, y): lower-arm angle and head-suspension extension.

    State ``x = [alpha, y, alpha', y']``.
    """

    dof_names = ('lower_arm_angle', 'head_suspension')

    def __init__(self, *, frame_mass_eq: float, head_mass: float, frame_stiffness: float,
                 head_stiffness: float, frame_damping: float, head_damping: float,
                 static_force: float, upper_arm_fraction: float, drive: DriveTorque,
                 gravity: float = G, form: str = 'lagrange', name: str = '',
                 stroke_end: tuple[float, float, float, float] | None = None):
        if form not in ('lagrange', 'kane'):
            raise ValueError(f'form must be lagrange or kane, got {form!r}')
        self.name = name
        self.ma = float(frame_mass_eq)
        self.M6 = float(head_mass)
        self.ka = float(frame_stiffness)
        self.ks = float(head_stiffness)
        self.ca = float(frame_damping)
        self.cs = float(head_damping)
        self.F0 = float(static_force)
        self.frac = float(upper_arm_fraction)
        self.drive = drive
        self.g = float(gravity)
        self.form = form
        self._derive()
        # Stroke ends of the lower arm: (lower, upper) angle (rad), stiffness (N m/rad),
        # damping (N m s/rad).
        self.stroke_end = checked_stroke_end(stroke_end, self.alpha0,
                                             f'working angle {self.alpha0:.4f}', '(rad)')

    # ----------------------------------------------------------------- derived geometry
    def _derive(self) -> None:
        """Working angle, arm masses and arm length from the stated assumptions."""
        drive = self.drive

        def stationarity(a):  # d/da [T / cos a] * cos^2 a
            return drive.slope(a) * math.cos(a) + drive(a) * math.sin(a)

        lo, hi = float(drive.a[0]), min(float(drive.a[-1]), 1.5)
        if stationarity(lo) * stationarity(hi) > 0:
            raise ConfigError("drive torque has no working point where T/h' is stationary "
                              f'between {lo} and {hi} rad')
        a0 = brentq(stationarity, lo, hi, xtol=1e-14)
        c0 = math.cos(a0)
        f = self.frac
        # Frame equivalent mass at the head, per kg of frame mass (independent of L):
        # Jf / h'^2 = [m1/3 + m2 (1/3 + 2 cos^2)] / (4 cos^2).
        per_kg = ((1.0 - f) / 3.0 + f * (1.0 / 3.0 + 2.0 * c0 * c0)) / (4.0 * c0 * c0)
        m = self.ma / per_kg
        self.m1 = (1.0 - f) * m
        self.m2 = f * m
        # Statics at a0 with contact force F0: T = (W_f + M6 g + F0) * 2 L cos a0, where
        # W_f = g (m1/4 + 3 m2/4) is the frame weight referred to the head.
        w_f = self.g * (self.m1 / 4.0 + 3.0 * self.m2 / 4.0)
        torque = drive(a0)
        if torque <= 0:
            raise ConfigError(f'drive torque at the working angle is {torque:g} N m (<= 0)')
        self.L = torque / (2.0 * c0 * (w_f + self.M6 * self.g + self.F0))
        self.alpha0 = a0
        self.h0 = 2.0 * self.L * math.sin(a0)
        # Suspension extension at the working point (compressed by weight and F0).
        self.y0 = -(self.M6 * self.g + self.F0) / self.ks
        # Frame-spring free height: the frame top at alpha0.
        self.h_spring = self.h0

    # ------------------------------------------------------------------ config reading
    @classmethod
    def from_params(cls, p: ParamReader, name: str = '') -> 'LagrangePantograph':
        """Build from a config's ``parameters`` (keys as in ec160_lagrange.yaml)."""
        angles = p.vector('drive_angles', minimum=0.0)
        torques = p.vector('drive_torques')
        if len(angles) != len(torques):
            raise ConfigError(f'{p.where}: drive_angles and drive_torques differ in length')
        try:
            drive = DriveTorque(angles, torques)
        except ValueError as exc:
            raise ConfigError(f'{p.where}: {exc}') from None
        stroke = read_stroke_end(p)
        kwargs = dict(
            frame_mass_eq=p.number('frame_equivalent_mass', positive=True),
            head_mass=p.number('head_mass', positive=True),
            frame_stiffness=p.number('frame_stiffness', nonneg=True),
            head_stiffness=p.number('head_stiffness', positive=True),
            frame_damping=p.number('frame_damping', nonneg=True),
            head_damping=p.number('head_damping', nonneg=True),
            static_force=p.number('static_force', positive=True),
            upper_arm_fraction=p.number('upper_arm_mass_fraction', minimum=0.0, maximum=1.0),
            drive=drive,
            gravity=p.number('gravity', G, positive=True),
            form=p.string('form', 'lagrange', choices=('lagrange', 'kane')),
            name=name,
            stroke_end=stroke,
        )
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f'{p.where}: {exc}') from None

    # ------------------------------------------------------------- closed-form (eq. 4)
    def coefficients(self, alpha: float) -> tuple[float, float, float, float, float]:
        """Return Ja, ky, ha, hy, Da of eq. (4) at ``alpha``."""
        L, m2, M6 = self.L, self.m2, self.M6
        c = math.cos(alpha)
        s = math.sin(alpha)
        L2 = L * L
        ja = self.m1 * L2 / 3.0 + m2 * L2 * (1.0 / 3.0 + 2.0 * c * c) + 4.0 * M6 * L2 * c * c
        ky = 2.0 * M6 * L * c
        ha = -(m2 + 2.0 * M6) * L2 * 2.0 * s * c  # Ja'/2
        hy = -2.0 * M6 * L * s  # ky'
        da = self.ca * 4.0 * L2 * c * c  # frame damper ca acting on the frame-top height
        return ja, ky, ha, hy, da

    def generalised_forces(self, t: float, alpha: float, y: float, fc: float,
                           fa: float) -> tuple[float, float]:
        """Qa, Qy of eq. (4) without the velocity and suspension terms (eq. 3)."""
        L = self.L
        c = math.cos(alpha)
        hp = 2.0 * L * c
        h = 2.0 * L * math.sin(alpha)
        t_ext = self.drive(alpha)
        t_grav = -self.g * L * c * (self.m1 / 2.0 + 1.5 * self.m2)
        t_spring = -self.ka * (h - self.h_spring) * hp
        head = -self.M6 * self.g - fc  # vertical force on the head
        qa = t_ext + t_grav + t_spring + (head + fa) * hp
        qy = head
        return qa, qy

    def torques(self, alpha: float, fc: float = 0.0, fa: float = 0.0) -> dict[str, float]:
        """Split Qa as eq. (3) does: drive, gravity (frame and head), spring, contact.

        ``actuator`` is the lift or control force ``fa`` at the frame top. The values sum
        to Qa of :meth:`generalised_forces`.
        """
        L = self.L
        c = math.cos(alpha)
        hp = 2.0 * L * c
        h = 2.0 * L * math.sin(alpha)
        return {
            'drive': self.drive(alpha),
            'gravity': -self.g * L * c * (self.m1 / 2.0 + 1.5 * self.m2) - self.M6 * self.g * hp,
            'spring': -self.ka * (h - self.h_spring) * hp,
            'contact': -fc * hp,
            'actuator': fa * hp,
        }

    def stop_moment(self, alpha: float, alpha_dot: float) -> float:
        """Moment (N m) of the stroke ends on alpha: zero between them, never pulling."""
        if self.stroke_end is None:
            return 0.0
        return one_sided_stop(alpha, alpha_dot, self.stroke_end)

    def _rhs_lagrange(self, t, alpha, y, da_, dy, fc, fa):
        ja, ky, ha, hy, damp = self.coefficients(alpha)
        qa, qy = self.generalised_forces(t, alpha, y, fc, fa)
        r1 = qa - ha * da_ * da_ - damp * da_ + self.stop_moment(alpha, da_)
        r2 = qy - hy * da_ * da_ - self.cs * dy - self.ks * y
        det = ja * self.M6 - ky * ky
        return (self.M6 * r1 - ky * r2) / det, (ja * r2 - ky * r1) / det

    # ------------------------------------------------------------- Kane's method (10)
    def _bodies(self, alpha: float):
        """Per body: mass, inertia, partial velocities, velocity-derivative terms.

        Returns tuples (m, I, v_a, v_y, dv_a, w_a) with v_a, v_y the partial velocities of
        the mass centre for alpha' and y', dv_a = d(v_a)/d(alpha) (the centripetal part of
        the acceleration is dv_a * alpha'^2) and w_a the partial angular velocity.
        """
        L = self.L
        c = math.cos(alpha)
        s = math.sin(alpha)
        lower = (self.m1, self.m1 * L * L / 12.0,
                 (-0.5 * L * s, 0.5 * L * c), (0.0, 0.0), (-0.5 * L * c, -0.5 * L * s), 1.0)
        # Upper arm: from the knee (L c, L s) to the frame top (0, 2 L s).
        upper = (self.m2, self.m2 * L * L / 12.0,
                 (-0.5 * L * s, 1.5 * L * c), (0.0, 0.0), (-0.5 * L * c, -1.5 * L * s), -1.0)
        head = (self.M6, 0.0, (0.0, 2.0 * L * c), (0.0, 1.0), (0.0, -2.0 * L * s), 0.0)
        return lower, upper, head

    def _rhs_kane(self, t, alpha, y, da_, dy, fc, fa):
        L = self.L
        c = math.cos(alpha)
        bodies = self._bodies(alpha)
        # Generalised inertia: M q'' + b = -F*; active: F. Solve M q'' = F - b.
        m11 = m12 = m22 = 0.0
        b1 = b2 = 0.0
        f1 = f2 = 0.0
        for m, inertia, va, vy, dva, wa in bodies:
            m11 += m * (va[0] * va[0] + va[1] * va[1]) + inertia * wa * wa
            m12 += m * (va[0] * vy[0] + va[1] * vy[1])
            m22 += m * (vy[0] * vy[0] + vy[1] * vy[1])
            acc = (dva[0] * da_ * da_, dva[1] * da_ * da_)
            b1 += m * (acc[0] * va[0] + acc[1] * va[1])
            b2 += m * (acc[0] * vy[0] + acc[1] * vy[1])
            # gravity on the mass centre
            f1 += -m * self.g * va[1]
            f2 += -m * self.g * vy[1]
        # Frame top P = (0, 2 L sin a): partial velocity (0, 2 L c) for alpha', 0 for y'.
        vp = 2.0 * L * c
        h = 2.0 * L * math.sin(alpha)
        hdot = vp * da_
        f_frame = -self.ka * (h - self.h_spring) - self.ca * hdot + fa
        f_susp = self.ks * y + self.cs * dy  # tension of the suspension, pulls P up, head down
        f1 += (f_frame + f_susp) * vp
        # the head's partial velocities: (0, 2 L c) and (0, 1)
        f1 += (-f_susp - fc) * vp
        f2 += -f_susp - fc
        f1 += self.drive(alpha) * 1.0  # drive torque on the lower arm, partial ang. vel. 1
        f1 += self.stop_moment(alpha, da_)  # stroke ends on the lower arm, the same way
        r1 = f1 - b1
        r2 = f2 - b2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    # ------------------------------------------------------------- Pantograph interface
    @property
    def n_state(self) -> int:
        """Four states: alpha, y, alpha', y'."""
        return 4

    def rhs(self, t: float, x: np.ndarray, fc: float, fa: float) -> np.ndarray:
        """Return dx/dt by the configured form (Lagrange eq. 4 or Kane eq. 10)."""
        alpha, y, da_, dy = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        if self.form == 'lagrange':
            dda, ddy = self._rhs_lagrange(t, alpha, y, da_, dy, fc, fa)
        else:
            dda, ddy = self._rhs_kane(t, alpha, y, da_, dy, fc, fa)
        return np.array((da_, dy, dda, ddy))

    def rhs_lagrange(self, t, x, fc, fa) -> np.ndarray:
        """Return dx/dt by the Lagrange form whatever ``form`` is configured."""
        dda, ddy = self._rhs_lagrange(t, x[0], x[1], x[2], x[3], fc, fa)
        return np.array((x[2], x[3], dda, ddy))

    def rhs_kane(self, t, x, fc, fa) -> np.ndarray:
        """Return dx/dt by Kane's method whatever ``form`` is configured."""
        dda, ddy = self._rhs_kane(t, x[0], x[1], x[2], x[3], fc, fa)
        return np.array((x[2], x[3], dda, ddy))

    def head_height(self, alpha: float, y: float) -> float:
        """Head height (m) relative to the working position."""
        return 2.0 * self.L * math.sin(alpha) + y - (self.h0 + self.y0)

    def head(self, x: np.ndarray) -> tuple[float, float]:
        """Return the head's height above the working position and its velocity."""
        alpha, y, da_, dy = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        return (self.head_height(alpha, y),
                2.0 * self.L * math.cos(alpha) * da_ + dy)

    def static_uplift(self, alpha: float) -> float:
        """Return the static contact force (N) the frame holds at ``alpha``, fa = 0."""
        hp = 2.0 * self.L * math.cos(alpha)
        qa0, _ = self.generalised_forces(0.0, alpha, 0.0, 0.0, 0.0)
        return qa0 / hp

    def static_state(self, wire_height: float, contact_stiffness: float) -> np.ndarray:
        """Return the equilibrium pressed against a wire at ``wire_height`` (m)."""
        if not contact_stiffness > 0:
            raise ValueError('contact stiffness must be > 0')
        z_w = float(wire_height)

        def residual(alpha):
            # Given alpha, the head force balance fixes fc (uplift at alpha); the head then
            # sits at the wire plus the penetration fc / k.
            fc = self.static_uplift(alpha)
            y = -(self.M6 * self.g + fc) / self.ks
            return self.head_height(alpha, y) - (z_w + max(fc, 0.0) / contact_stiffness)

        lo, hi = 1e-3, min(1.5, float(self.drive.a[-1]))
        grid = np.linspace(lo, hi, 300)
        vals = [residual(a) for a in grid]
        # Root nearest the working angle.
        best = None
        for i in range(len(grid) - 1):
            if vals[i] == 0.0 or vals[i] * vals[i + 1] < 0:
                root = brentq(residual, grid[i], grid[i + 1], xtol=1e-14)
                if best is None or abs(root - self.alpha0) < abs(best - self.alpha0):
                    best = root
        if best is None:
            raise ValueError(f'no static equilibrium against a wire at {z_w:g} m')
        fc = self.static_uplift(best)
        if fc <= 0:
            raise ValueError(f'the drive does not reach a wire at {z_w:g} m (uplift {fc:g} N)')
        y = -(self.M6 * self.g + fc) / self.ks
        return np.array((best, y, 0.0, 0.0))

    def working_state(self) -> np.ndarray:
        """Return the state at the working point (alpha0, contact force F0)."""
        return np.array((self.alpha0, self.y0, 0.0, 0.0))

    def efforts(self, x: np.ndarray, fc: float, fa: float) -> np.ndarray:
        """Net generalised force on alpha (N m) and y (N), velocity and stop terms included."""
        alpha, y, da_, dy = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        _, _, ha, hy, damp = self.coefficients(alpha)
        qa, qy = self.generalised_forces(0.0, alpha, y, fc, fa)
        return np.array((qa - ha * da_ * da_ - damp * da_ + self.stop_moment(alpha, da_),
                         qy - hy * da_ * da_ - self.cs * dy - self.ks * y))

    def linear_mck(self) -> None:
        """Return None: the model is nonlinear (use :meth:`linearise` for its modes).

        The integrator treats a model whose ``linear_mck()`` is not None as linear and
        steps it exactly with matrix exponentials, which would be wrong here.
        """
        return None

    def linearise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mass, damping, stiffness in (alpha, y) about the working point, fc held at F0.

        The stiffness is the numerical Jacobian of the generalised forces (the drive
        characteristic is piecewise linear, so a central difference is exact within a
        segment).
        """
        a0, y0 = self.alpha0, self.y0
        ja, ky, _, _, damp = self.coefficients(a0)
        mass = np.array([[ja, ky], [ky, self.M6]])
        damping = np.array([[damp, 0.0], [0.0, self.cs]])
        eps = 1e-6

        def q(a, y):
            qa, qy = self.generalised_forces(0.0, a, y, self.F0, 0.0)
            return np.array((qa, qy - self.ks * y))

        k = np.empty((2, 2))
        k[:, 0] = -(q(a0 + eps, y0) - q(a0 - eps, y0)) / (2 * eps)
        k[:, 1] = -(q(a0, y0 + eps) - q(a0, y0 - eps)) / (2 * eps)
        return mass, damping, k

    def head_coordinates(self) -> np.ndarray:
        """Return the matrix taking (alpha, y) to (frame-top z, head z) at alpha0."""
        hp = 2.0 * self.L * math.cos(self.alpha0)
        return np.array([[hp, 0.0], [hp, 1.0]])
