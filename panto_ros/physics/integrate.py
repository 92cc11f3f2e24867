"""Fixed-step integration of a pantograph against a moving contact wire.

A real-time loop ticks at a fixed rate (1 kHz by default); each tick advances the
pantograph by ``dt`` in ``substeps`` classical fourth-order Runge-Kutta steps. Over the
tick the contact wire is taken at its state at the start of the tick, extrapolated
linearly with its velocity: that is what a rig or the catenary node supplies, and it
makes the batch simulator and the DDS loop exchange exactly the same values.

The contact force is evaluated inside every Runge-Kutta stage from the penalty law,
so the stiff contact spring is resolved at the sub-step, not at the tick.
"""

from __future__ import annotations

import numpy as np

from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.pantograph.base import Pantograph


def rk4_step(f, t: float, x: np.ndarray, h: float) -> np.ndarray:
    """Advance ``x' = f(t, x)`` by one classical Runge-Kutta step of size ``h``."""
    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, x + 0.5 * h * k2)
    k4 = f(t + h, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class PantographStepper:
    """Advances a pantograph by fixed ticks against a wire given at the tick start."""

    def __init__(self, pantograph: Pantograph, contact: PenaltyContact, dt: float,
                 substeps: int = 4):
        if not dt > 0:
            raise ValueError(f'dt must be > 0, got {dt!r}')
        if substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps!r}')
        self.pantograph = pantograph
        self.contact = contact
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.h = self.dt / self.substeps

    def contact_force(self, x: np.ndarray, z_wire: float, v_wire: float) -> float:
        """Contact force for state ``x`` and the wire at (``z_wire``, ``v_wire``)."""
        zh, vh = self.pantograph.head(x)
        return self.contact.force(zh, vh, z_wire, v_wire)

    def step(self, t: float, x: np.ndarray, z_wire: float, v_wire: float,
             actuator: float = 0.0) -> np.ndarray:
        """Return the state at ``t + dt``; the wire moves as z_wire + v_wire (s - t)."""
        panto = self.pantograph
        head = panto.head
        force = self.contact.force

        def f(s, y):
            zw = z_wire + v_wire * (s - t)
            zh, vh = head(y)
            return panto.rhs(s, y, force(zh, vh, zw, v_wire), actuator)

        h = self.h
        for i in range(self.substeps):
            x = rk4_step(f, t + i * h, x, h)
        return panto.project(x)

    def step_wires(self, t: float, x: np.ndarray, wires, actuator: float = 0.0) -> np.ndarray:
        """Return the state at ``t + dt`` against several wires ``[(z, v), ...]``.

        The panhead is in penalty contact with each wire (an overlap span); the forces
        add. Each wire moves as z + v (s - t) over the tick, as in :meth:`step`.
        """
        panto = self.pantograph
        head = panto.head
        force = self.contact.force

        def f(s, y):
            zh, vh = head(y)
            fc = 0.0
            for zw, vw in wires:
                fc += force(zh, vh, zw + vw * (s - t), vw)
            return panto.rhs(s, y, fc, actuator)

        h = self.h
        for i in range(self.substeps):
            x = rk4_step(f, t + i * h, x, h)
        return panto.project(x)


class LinearStepper(PantographStepper):
    """Exact tick update for linear pantographs (``linear_mck()`` is not None).

    Between contact changes the pantograph, the penalty spring and a wire moving
    linearly in time form a linear time-invariant system, so the tick is the matrix
    exponential of the augmented state [y, y', load, z_wire, v_wire] (one matrix for
    "in contact", one for "free"). A tick over which the contact state changes falls
    back to the Runge-Kutta sub-steps of :class:`PantographStepper`, which resolve the
    switch at the sub-step; so does a tick that starts or ends outside the model's
    linear range (``in_linear_range``: a stroke end). The result is exact to rounding
    where contact holds, and costs one small matrix-vector product a tick.
    """

    def __init__(self, pantograph: Pantograph, contact: PenaltyContact, dt: float,
                 substeps: int = 4):
        super().__init__(pantograph, contact, dt, substeps)
        from scipy.linalg import expm
        mck = pantograph.linear_mck()
        if mck is None:
            raise ValueError(f'{pantograph.name}: not a linear model')
        M, C, K = mck
        n = M.shape[0]
        self.n = n
        minv = np.linalg.inv(M)
        # Load on each coordinate per unit of the actuated load and per static load; the
        # model's own rhs defines them, so read them off it rather than re-deriving.
        zeros = np.zeros(2 * n)
        base = pantograph.rhs(0.0, zeros, 0.0, 0.0)[n:]
        act = pantograph.rhs(0.0, zeros, 0.0, 1.0)[n:] - base
        unit_fc = base - pantograph.rhs(0.0, zeros, 1.0, 0.0)[n:]
        head_pos = np.zeros(2 * n)
        head_vel = np.zeros(2 * n)
        e = np.eye(2 * n)
        for i in range(2 * n):
            zh, vh = pantograph.head(e[i])
            head_pos[i], head_vel[i] = zh, vh
        self._head_pos = head_pos
        self._head_vel = head_vel
        m = 2 * n + 4  # x, constant 1 (static load), actuator, z_wire, v_wire
        A = np.zeros((m, m))
        A[:n, n:2 * n] = np.eye(n)
        A[n:2 * n, :n] = -minv @ K
        A[n:2 * n, n:2 * n] = -minv @ C
        A[n:2 * n, 2 * n] = base
        A[n:2 * n, 2 * n + 1] = act
        A[2 * n + 2, 2 * n + 3] = 1.0  # z_wire' = v_wire
        Ac = A.copy()
        kc, cc = contact.stiffness, contact.damping
        # fc = kc (zh - zw) + cc (vh - vw), acting on the head through unit_fc.
        Ac[n:2 * n, :2 * n] -= np.outer(unit_fc, kc * head_pos + cc * head_vel)
        Ac[n:2 * n, 2 * n + 2] += unit_fc * kc
        Ac[n:2 * n, 2 * n + 3] += unit_fc * cc
        self._phi_free = expm(A * self.dt)[:2 * n]
        self._phi_contact = expm(Ac * self.dt)[:2 * n]
        # Against k wires in contact at once (an overlap) the penalty springs add: k kc
        # and k cc against the wires' mean, which moves at their mean rate.
        self._A, self._dAc = A, Ac - A
        self._phi_k = {1: self._phi_contact}
        self._aug = np.zeros(m)
        self._aug[2 * n] = 1.0
        # A model linear only between limits (modelled stroke ends) is stepped by
        # Runge-Kutta on its full rhs wherever a tick starts or ends beyond them.
        self._linear = pantograph.in_linear_range

    def step(self, t, x, z_wire, v_wire, actuator=0.0):
        """Return the state at ``t + dt`` (exact while the contact state holds)."""
        f0 = self.contact_force(x, z_wire, v_wire)
        aug = self._aug
        aug[:2 * self.n] = x
        aug[2 * self.n + 1] = actuator
        aug[2 * self.n + 2] = z_wire
        aug[2 * self.n + 3] = v_wire
        phi = self._phi_contact if f0 > 0.0 else self._phi_free
        x1 = phi @ aug
        f1 = self.contact_force(x1, z_wire + v_wire * self.dt, v_wire)
        if (f1 > 0.0) == (f0 > 0.0) and self._linear(x1) and self._linear(x):
            return x1
        return super().step(t, x, z_wire, v_wire, actuator)


    def step_wires(self, t, x, wires, actuator=0.0):
        """Return the state at ``t + dt`` against several wires.

        Exact while no wire's contact state changes over the tick; Runge-Kutta otherwise.
        """
        if len(wires) == 1:
            return self.step(t, x, wires[0][0], wires[0][1], actuator)
        on0 = [self.contact_force(x, z, v) > 0.0 for z, v in wires]
        k = sum(on0)
        if k == 0:
            phi, zw, vw = self._phi_free, wires[0][0], wires[0][1]
        else:
            phi = self._phi_k.get(k)
            if phi is None:
                from scipy.linalg import expm
                phi = expm((self._A + k * self._dAc) * self.dt)[:2 * self.n]
                self._phi_k[k] = phi
            zw = sum(z for (z, _), on in zip(wires, on0) if on) / k
            vw = sum(v for (_, v), on in zip(wires, on0) if on) / k
        aug = self._aug
        aug[:2 * self.n] = x
        aug[2 * self.n + 1] = actuator
        aug[2 * self.n + 2] = zw
        aug[2 * self.n + 3] = vw
        x1 = phi @ aug
        on1 = [self.contact_force(x1, z + v * self.dt, v) > 0.0 for z, v in wires]
        if on1 == on0 and self._linear(x1) and self._linear(x):
            return x1
        return PantographStepper.step_wires(self, t, x, wires, actuator)


def make_stepper(pantograph: Pantograph, contact: PenaltyContact, dt: float,
                 substeps: int = 4, exact: bool = True) -> PantographStepper:
    """Pick the exact stepper for linear models, the Runge-Kutta one otherwise."""
    if exact and pantograph.linear_mck() is not None:
        return LinearStepper(pantograph, contact, dt, substeps)
    return PantographStepper(pantograph, contact, dt, substeps)
