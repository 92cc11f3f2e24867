"""Modal model of a high-speed pantograph under aerodynamic load (001_71813f155f1cad3b.txt).

The paper superposes the first modes of a flexible FE pantograph (Sec. 4, eqs. 7-18):
``m_i y_i'' + c_i y_i' + k_i y_i = f_pi`` with ``k_i = m_i w_i^2``, ``c_i = 2 m_i z_i w_i``
and the generalised loads ``f_p = U^T f`` of the mapped aerodynamic forces, written as
the state space ``X' = A X + U`` (eq. 17); the head displacement is ``sum phi_i q_i``
(eq. 18). Its modes (Table 7, with preload) were computed with the contact wire as a
vertical spring at the strip midpoint and the airbag as a 3300 N/m spring (Sec. 3.2);
the contact force is 70 N + k_c * head displacement (Sec. 5), k_c = 4500 N/m (NOTES.md).

The paper does not give the number of modes kept, the modal masses, the damping ratios,
the mode shapes at the panhead or at the loaded components, or the load histories. What
this model assumes for each is in ``config/pantographs/hs_modal.yaml``; in short: all ten
modes of Table 7 are in the state; only the first (vertical bounce of head and upper
arm, Sec. 3.2) moves the strip midpoint vertically; its modal mass follows from its
2.29 Hz and the two springs the paper names (the wire spring and the airbag, assumed to
act 1:1 at the head); its shape at the components follows the rigid frame turning about
its base pivot, vertically (uplift) and fore and aft (the arms' resistance does work as
the knee swings; the sign flips with the knuckle orientation).

Because the project couples pantographs to a catenary through the contact force, this
class is the pantograph alone: the wire spring k_c that the paper's modes contain is
taken out of the modal stiffness (``K = diag(m w^2) - k_c phi_h phi_h^T``); the catenary
or a spring contact puts it back. Coordinates are modal displacements about the static
working position (preload F0 against the wire at nominal height): the head is at
``z = phi_h . q``. ``fc`` acts down on the head, ``fa`` up on it.

Optionally the head has stroke ends (config ``stroke_end``, an assumption of this
project, not in 001): stiff damped one-sided stops on the physical head displacement
``z`` that the modes represent (mode 1 is the frame turning on its pivot), applied
through ``phi_h`` like the contact force. The model is linear between them; beyond them
:meth:`in_linear_range` says False, so the exact stepper takes Runge-Kutta sub-steps.
"""

from __future__ import annotations

import numpy as np

from panto_ros.physics.pantograph.aero import DIRECTIONS, TunnelEntry, UpliftTable
from panto_ros.physics.pantograph.base import Pantograph
from panto_ros.physics.pantograph.stroke import (
    checked_stroke_end,
    one_sided_stop,
    read_stroke_end,
)
from panto_ros.physics.params import ConfigError, ParamReader


class ModalPantograph(Pantograph):
    """Modal superposition with aerodynamic uplift and a tunnel-entry load history.

    State ``x = [q_1..q_N, q_1'..q_N']``.
    """

    def __init__(self, *, frequencies_hz, damping_ratios, modal_masses, head_shape,
                 component_shapes: dict[str, np.ndarray], embedded_contact_stiffness: float,
                 drag_shapes: dict[str, np.ndarray] | None = None,
                 static_force: float, uplift: UpliftTable | None = None,
                 speed_kmh: float = 0.0, direction: str = 'knuckle-upstream',
                 tunnel: TunnelEntry | None = None, name: str = '',
                 stroke_end: tuple[float, float, float, float] | None = None):
        self.name = name
        self.f = np.asarray(frequencies_hz, dtype=float)
        n = self.f.size
        self.zeta = np.asarray(damping_ratios, dtype=float)
        self.m = np.asarray(modal_masses, dtype=float)
        self.phi = np.asarray(head_shape, dtype=float)
        for arr, what in ((self.zeta, 'damping_ratios'), (self.m, 'modal_masses'),
                          (self.phi, 'head_shape')):
            if arr.size != n:
                raise ConfigError(f'{what} has {arr.size} values for {n} modes')
        self.shapes = {k: np.asarray(v, dtype=float) for k, v in component_shapes.items()}
        for k, v in self.shapes.items():
            if v.size != n:
                raise ConfigError(f'component_shapes.{k} has {v.size} values for {n} modes')
        self.drag_shapes = {k: np.asarray(v, dtype=float)
                            for k, v in (drag_shapes or {}).items()}
        for k, v in self.drag_shapes.items():
            if v.size != n:
                raise ConfigError(f'drag_shapes.{k} has {v.size} values for {n} modes')
        self.kc = float(embedded_contact_stiffness)
        self.F0 = float(static_force)
        self.dof_names = tuple(f'mode_{i + 1}' for i in range(n))
        w = 2.0 * np.pi * self.f
        self.omega = w
        self.K_paper = np.diag(self.m * w * w)  # modal stiffness with the wire spring
        self.K = self.K_paper - self.kc * np.outer(self.phi, self.phi)
        if np.min(np.linalg.eigvalsh(self.K)) <= 0:
            raise ConfigError('taking the embedded contact spring out of the modes leaves a '
                              'non-positive stiffness: modal mass too small for k_c')
        self.C = np.diag(2.0 * self.zeta * w * self.m)
        self.M = np.diag(self.m)
        self._minv = 1.0 / self.m
        self._n = n
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -self.K * self._minv[:, None]
        a[n:, n:] = -self.C * self._minv[:, None]
        self._A = a
        self._phi_scaled = np.concatenate([np.zeros(n), self.phi * self._minv])
        # The head sees few modes (one in hs_modal): sum those terms, skip the rest.
        self._head_terms = [(int(i), float(self.phi[i])) for i in np.flatnonzero(self.phi)]
        # Stroke ends of the head displacement: (lower, upper) (m from the working
        # position), stiffness (N/m), damping (N s/m).
        self.stroke_end = checked_stroke_end(stroke_end, 0.0, '0',
                                             '(m from the working position)')
        if self.stroke_end is not None:
            self._stroke_lo, self._stroke_hi = self.stroke_end[:2]
        self.uplift_table = uplift
        self.tunnel = tunnel
        self.speed_kmh = float(speed_kmh)
        self.direction = direction
        self._set_loads()

    # -------------------------------------------------------------------- loads
    def set_speed(self, speed: float) -> None:
        """Follow the train speed (m/s): the aerodynamic loads depend on it."""
        self.set_operating(speed * 3.6)

    def set_operating(self, speed_kmh: float, direction: str | None = None,
                      tunnel: TunnelEntry | None | str = 'keep') -> None:
        """Set the train speed (km/h), orientation and tunnel history used by the loads.

        ``tunnel=None`` applies the tabulated (in-tunnel) loads at all times; a
        :class:`TunnelEntry` with ``entry_s < 0`` the open-air level at all times.
        """
        self.speed_kmh = float(speed_kmh)
        if direction is not None:
            self.direction = direction
        if tunnel != 'keep':
            self.tunnel = tunnel
        elif self.tunnel is not None:
            t = self.tunnel
            self.tunnel = TunnelEntry(speed_kmh, t.entry_s, t.tunnel_length_m,
                                      t.rise_length_m, t.tunnel_factor)
        self._set_loads()

    def component_uplift(self) -> dict[str, float]:
        """Tabulated (in-tunnel) uplift of each shaped component at the current speed."""
        if self.uplift_table is None or self.speed_kmh <= 0:
            return {k: 0.0 for k in self.shapes}
        return {k: self.uplift_table.uplift(k, self.speed_kmh, self.direction)
                for k in self.shapes}

    def component_resistance(self) -> dict[str, float]:
        """Tabulated (in-tunnel) resistance of each drag-shaped component (N, < 0)."""
        if self.uplift_table is None or self.speed_kmh <= 0:
            return {k: 0.0 for k in self.drag_shapes}
        return {k: self.uplift_table.resistance(k, self.speed_kmh, self.direction)
                for k in self.drag_shapes}

    def drag_sign(self) -> float:
        """+1 knuckle-upstream (the shapes as given), -1 downstream (the frame mirrored)."""
        return 1.0 if self.direction == 'knuckle-upstream' else -1.0

    def _set_loads(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ConfigError(f'direction must be one of {DIRECTIONS}, got {self.direction!r}')
        gen = np.zeros(self.f.size)
        for k, u in self.component_uplift().items():
            gen += self.shapes[k] * u  # f_p = U^T f (eq. 11): vertical part
        self.gen_uplift = gen.copy()
        sign = self.drag_sign()
        for k, r in self.component_resistance().items():
            gen += sign * self.drag_shapes[k] * r  # fore-aft part (x along travel)
        self.gen_drag = gen - self.gen_uplift
        self.gen_aero = gen
        self._gen_scaled = np.concatenate([np.zeros(self._n), gen * self._minv])

    def aero_factor(self, t: float) -> float:
        """Factor on the tabulated loads at time ``t`` (1 without a tunnel history)."""
        return 1.0 if self.tunnel is None else self.tunnel.factor(t)

    def modal_load(self, t: float) -> np.ndarray:
        """Generalised aerodynamic load on each mode at ``t`` (N)."""
        return self.gen_aero * self.aero_factor(t)

    # -------------------------------------------------------------------- config
    @classmethod
    def from_params(cls, p: ParamReader, name: str = '') -> 'ModalPantograph':
        """Build from a config's ``parameters`` (keys as in hs_modal.yaml)."""
        f = p.vector('frequencies_hz', positive=True)
        n = len(f)
        zeta = p.vector('damping_ratios', length=n, nonneg=True, maximum=1.0)
        masses = p.vector('modal_masses', length=n, positive=True)
        head = p.vector('head_shape', length=n)
        cs = p.section('component_shapes')
        shapes = {}
        for key in sorted(cs.data):
            shapes[key] = cs.vector(key, length=n)
        cs.done()
        drag = {}
        if p.has('drag_shapes'):
            ds = p.section('drag_shapes')
            for key in sorted(ds.data):
                drag[key] = ds.vector(key, length=n)
            ds.done()
        kc = p.number('embedded_contact_stiffness', nonneg=True)
        f0 = p.number('static_force', positive=True)
        aero = p.section('aero')
        table_dir = aero.string('tables')
        speed = aero.number('speed_kmh', nonneg=True, maximum=700.0)
        direction = aero.string('direction', choices=DIRECTIONS)
        entry = aero.number('tunnel_entry_s')
        tunnel = TunnelEntry(
            speed_kmh=max(speed, 1e-9), entry_s=entry,
            tunnel_length_m=aero.number('tunnel_length_m', positive=True),
            rise_length_m=aero.number('rise_length_m', positive=True),
            tunnel_factor=aero.number('tunnel_factor', minimum=1.0))
        aero.done()
        stroke = read_stroke_end(p)
        # a relative path is as given; panto_ros.config makes a config file's tables
        # relative to the config folder before it calls here
        try:
            table = UpliftTable.from_csv(table_dir)
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(f'{p.where}: aero.tables: cannot read {table_dir}: {exc}') from None
        unknown = sorted((set(shapes) | set(drag)) - set(table.components()))
        if unknown:
            raise ConfigError(f'{p.where}: component_shapes: no table for {unknown}; '
                              f'known: {table.components()}')
        try:
            return cls(frequencies_hz=f, damping_ratios=zeta, modal_masses=masses,
                       head_shape=head, component_shapes=shapes, drag_shapes=drag,
                       embedded_contact_stiffness=kc, static_force=f0, uplift=table,
                       speed_kmh=speed, direction=direction, tunnel=tunnel, name=name,
                       stroke_end=stroke)
        except ConfigError as exc:
            raise ConfigError(f'{p.where}: {exc}') from None

    # -------------------------------------------------------------------- interface
    @property
    def n_state(self) -> int:
        """Twice the number of modes."""
        return 2 * self.f.size

    def rhs(self, t: float, x: np.ndarray, fc: float, fa: float) -> np.ndarray:
        """Return dx/dt: modal equations (15) with the wire spring taken out."""
        # x' = A x + B u (eq. 17): one small matrix product, then the two loads.
        out = self._A @ x
        out += self._gen_scaled * self.aero_factor(t)
        out += self._phi_scaled * (self.F0 - fc + fa)
        if self.stroke_end is not None:
            # the head height alone first: between the stops (always, in a normal run)
            # nothing more is computed
            z = 0.0
            for i, c in self._head_terms:
                z += c * x.item(i)
            if not self._stroke_lo <= z <= self._stroke_hi:
                out += self._phi_scaled * self.stop_force(x)
        return out

    def stop_force(self, x: np.ndarray) -> float:
        """Force (N, up) of the stroke ends on the head: zero between them, never pulling."""
        if self.stroke_end is None:
            return 0.0
        z, v = self.head(x)
        return one_sided_stop(z, v, self.stroke_end)

    def in_linear_range(self, x: np.ndarray) -> bool:
        """Whether the head is between its stroke ends (the modes are linear there)."""
        if self.stroke_end is None:
            return True
        lo, hi = self.stroke_end[:2]
        return lo <= self.head(x)[0] <= hi

    def head(self, x: np.ndarray) -> tuple[float, float]:
        """Return the strip midpoint's height and velocity (eq. 18)."""
        n = self._n
        z = v = 0.0
        for i, c in self._head_terms:
            z += c * x[i]
            v += c * x[n + i]
        return float(z), float(v)

    def static_state(self, wire_height: float, contact_stiffness: float) -> np.ndarray:
        """Return the equilibrium against a wire at ``wire_height`` under the t = 0 loads."""
        n = self.f.size
        k = self.K + contact_stiffness * np.outer(self.phi, self.phi)
        rhs = self.modal_load(0.0) + self.phi * (self.F0 + contact_stiffness * wire_height)
        q = np.linalg.solve(k, rhs)
        return np.concatenate([q, np.zeros(n)])

    def efforts(self, x: np.ndarray, fc: float, fa: float) -> np.ndarray:
        """Generalised force on each mode (N): elastic, damping and stroke-end terms included.

        The aerodynamic load is left out: it depends on time, which this call lacks.
        """
        n = self.f.size
        return (self.phi * (self.F0 - fc + fa + self.stop_force(x)) - self.C.diagonal() * x[n:]
                - self.K @ x[:n])

    def time_invariant(self) -> bool:
        """Whether the loads are constant in time (no tunnel history acting)."""
        return self.tunnel is None or self.tunnel.entry_s < 0 or not np.any(self.gen_aero)

    def linear_mck(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Modal M, C, K of the pantograph alone, or None while the loads vary in time.

        The integrator steps a model with a ``linear_mck()`` exactly, taking the load at
        t = 0 as constant; with the tunnel-entry history acting that would drop the
        history, so the model then asks for Runge-Kutta steps. :meth:`linearise` always
        returns the matrices.
        """
        return self.linearise() if self.time_invariant() else None

    def linearise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Modal mass, damping and stiffness of the pantograph alone (wire spring out).

        A vertical head force enters through ``head_shape``; adding
        ``k_c * outer(phi, phi)`` to the stiffness gives back the paper's Table 7 system.
        """
        return self.M.copy(), self.C.copy(), self.K.copy()
