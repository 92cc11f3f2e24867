"""Lumped-mass pantographs: a chain of N masses on springs and dampers.

Mass 0 is the lowest body (frame); mass N-1 is the panhead, which carries the contact
point. Element i joins mass i to mass i-1 (element 0 joins the frame to the roof).
This is the form of eq. (1) of 004_bfcaabf2d6163f0d.txt (two masses) and of the
EN 50318 reference pantograph, generalised to N masses (optionally with stroke ends:
stiff, damped unilateral stops on the frame, so a sustained force cannot drive the
model metres away; the chain stays linear between them):

    M y'' + C y' + K y = e_a (F_static + F_actuator) - e_h F_c  [- M g]

Displacements are measured from the reference configuration in which every spring is
at its free length (the working height); the static uplift acts on the actuated body
(the frame by default, where the drive acts). Gravity is optional: with it, the static
contact force is the uplift minus the weight. Monorail head equations of
002_5d83e21e814b2087.txt (eqs. 3-4) are the two-mass case with the head spring's free
length folded into the reference configuration.
"""

from __future__ import annotations

import numpy as np

from panto_ros.physics.pantograph.base import Pantograph
from panto_ros.physics.pantograph.stroke import checked_stroke_end, read_stroke_end
from panto_ros.physics.params import ConfigError, ParamReader

G = 9.80665  # m/s^2, standard gravity



def chain_matrices(masses, stiffness, damping):
    """Mass, damping and stiffness matrices of a chain of masses, springs and dampers.

    Spring and damper i join mass i to mass i - 1 (the first ones to the fixed base).
    """
    n = len(masses)
    M = np.diag(np.asarray(masses, dtype=float))
    C = np.zeros((n, n))
    K = np.zeros((n, n))
    for i in range(n):
        for mat, val in ((K, stiffness[i]), (C, damping[i])):
            mat[i, i] += val
            if i > 0:
                mat[i - 1, i - 1] += val
                mat[i, i - 1] -= val
                mat[i - 1, i] -= val
    return M, C, K


class LumpedPantograph(Pantograph):
    """A chain of masses, springs and viscous dampers with a static uplift force."""

    def __init__(self, masses, stiffness, damping, static_force: float, *,
                 actuated_body: int = 0, gravity: bool = False, name: str = '',
                 body_names: tuple[str, ...] | None = None,
                 stroke_end: tuple[float, float, float, float] | None = None):
        self.masses = np.asarray(masses, dtype=float)
        self.stiffness = np.asarray(stiffness, dtype=float)
        self.damping = np.asarray(damping, dtype=float)
        n = self.masses.size
        if n < 1 or self.stiffness.size != n or self.damping.size != n:
            raise ValueError('masses, stiffness and damping need one value per body')
        if not 0 <= actuated_body < n:
            raise ValueError(f'actuated_body must be in 0..{n - 1}, got {actuated_body}')
        self.n = n
        self.static_force = float(static_force)
        self.actuated_body = int(actuated_body)
        self.gravity = bool(gravity)
        self.name = name
        if body_names is None:
            body_names = tuple(f'mass_{i}' for i in range(n - 1)) + ('panhead',)
        self.dof_names = tuple(body_names)
        self._M, self._C, self._K = self._assemble()
        self._minv = 1.0 / self.masses
        self._load = np.zeros(n)
        self._load[self.actuated_body] = self.static_force
        if self.gravity:
            self._load -= self.masses * G
        self._ea = np.zeros(n)
        self._ea[self.actuated_body] = 1.0
        self._eh = np.zeros(n)
        self._eh[-1] = 1.0
        self._ih, self._iv = n - 1, 2 * n - 1  # the panhead's height and velocity in x
        # Stroke ends of the lowest body (the frame): (lower, upper, stiffness, damping).
        self.stroke_end = checked_stroke_end(stroke_end, 0.0, '0', '(m from the working height)',
                                             ValueError)

    @classmethod
    def from_params(cls, p: ParamReader, name: str = '') -> 'LumpedPantograph':
        """Build from a config's ``parameters`` mapping."""
        masses = p.vector('masses', positive=True)
        n = masses.size
        if n == 0:
            raise ConfigError(f"{p.where}: 'masses' must list at least one body")
        stiffness = p.vector('stiffness', length=n, nonneg=True)
        damping = p.vector('damping', length=n, nonneg=True)
        static = p.number('static_force')
        act = p.integer('actuated_body', 0, minimum=0, maximum=n - 1)
        gravity = p.boolean('gravity', False)
        stroke = read_stroke_end(p)
        if stroke is not None and not stroke[0] < 0.0 < stroke[1]:
            raise ConfigError(f"{p.where}: 'stroke_end' needs lower < 0 < upper (m from the "
                              f'working height), got {stroke[0]:g} and {stroke[1]:g}')
        names = None
        if p.has('body_names'):
            raw = p.data['body_names']
            if not isinstance(raw, list) or len(raw) != n or not all(
                    isinstance(s, str) and s for s in raw):
                raise ConfigError(f"{p.where}: 'body_names' must list {n} names")
            names = tuple(raw)
        return cls(masses, stiffness, damping, static, actuated_body=act, gravity=gravity,
                   name=name, body_names=names, stroke_end=stroke)

    def _assemble(self):
        return chain_matrices(self.masses, self.stiffness, self.damping)

    @property
    def n_state(self) -> int:
        """Positions then velocities of every body."""
        return 2 * self.n

    def linear_mck(self):
        """Return the mass, damping and stiffness matrices (the model is linear)."""
        return self._M.copy(), self._C.copy(), self._K.copy()

    def _stop_force(self, x) -> float:
        """Force (N, up) of the stroke ends on the frame: zero between them."""
        lo, hi, k, c = self.stroke_end
        y0, v0 = x[0], x[self.n]
        if y0 > hi:
            return -k * (y0 - hi) - c * v0
        if y0 < lo:
            return -k * (y0 - lo) - c * v0
        return 0.0

    def in_linear_range(self, x) -> bool:
        """Whether the frame is between its stroke ends (the chain is linear there)."""
        se = self.stroke_end
        return se is None or se[0] <= x[0] <= se[1]

    def rhs(self, t, x, fc, fa):
        """Return dx/dt of the chain."""
        n = self.n
        y = x[:n]
        v = x[n:]
        f = self._load + self._ea * fa - self._eh * fc - self._K @ y - self._C @ v
        if self.stroke_end is not None:
            f[0] += self._stop_force(x)
        out = np.empty(2 * n)
        out[:n] = v
        out[n:] = f * self._minv
        return out

    def head(self, x):
        """Panhead height and velocity."""
        return float(x[self._ih]), float(x[self._iv])

    def efforts(self, x, fc, fa):
        """Net force on each body (N)."""
        n = self.n
        out = self._load + self._ea * fa - self._eh * fc - self._K @ x[:n] - self._C @ x[n:]
        if self.stroke_end is not None:
            out[0] += self._stop_force(x)
        return out

    def static_state(self, wire_height, contact_stiffness):
        """Solve K y = load - e_h k_c (y_h - z_w) with the head pressed on the wire."""
        n = self.n
        K = self._K + contact_stiffness * np.outer(self._eh, self._eh)
        rhs = self._load + contact_stiffness * wire_height * self._eh
        try:
            y = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            raise ValueError(f'{self.name}: stiffness matrix is singular; the chain needs '
                             'a spring to the roof or a contact') from None
        if y[-1] <= wire_height:
            raise ValueError(f'{self.name}: no static contact: the uplift does not press the '
                             f'head on the wire ({self.static_contact_force():.1f} N)')
        return np.concatenate([y, np.zeros(n)])

    def static_contact_force(self) -> float:
        """Net static uplift at the head when the frame spring is relaxed (N)."""
        return float(self._load.sum())
