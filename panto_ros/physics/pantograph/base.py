"""The interface every pantograph model implements.

Conventions (see README, "Conventions"): SI units, z up. Heights are vertical
displacements from the nominal contact-wire height of the line (the pantograph's
working position), so a lumped model's spring forces are zero at its reference
configuration. The contact force is positive when the panhead presses the wire up.

A model is a first-order system ``x' = f(t, x, fc, fa)`` with a state vector of
fixed length. ``fc`` is the contact force acting down on the panhead contact point,
``fa`` the actuator (lift or active-control) force on the actuated body, added to the
model's own static uplift.
"""

from __future__ import annotations

import abc

import numpy as np


class Pantograph(abc.ABC):
    """A pantograph model usable by the integrator, the batch simulator and the node."""

    #: Config name (file stem under config/pantographs).
    name: str = ''
    #: Names of the generalised coordinates published in panhead/state (JointState).
    dof_names: tuple[str, ...] = ()

    @property
    @abc.abstractmethod
    def n_state(self) -> int:
        """Length of the first-order state vector."""

    @abc.abstractmethod
    def rhs(self, t: float, x: np.ndarray, fc: float, fa: float) -> np.ndarray:
        """Return dx/dt for contact force ``fc`` (N, down on the head) and actuator ``fa`` (N)."""

    @abc.abstractmethod
    def head(self, x: np.ndarray) -> tuple[float, float]:
        """Return the contact point's height (m) and vertical velocity (m/s)."""

    @abc.abstractmethod
    def static_state(self, wire_height: float, contact_stiffness: float) -> np.ndarray:
        """Return the static equilibrium state pressed against a wire held at ``wire_height``."""

    def positions(self, x: np.ndarray) -> np.ndarray:
        """Generalised coordinates, in the order of ``dof_names``."""
        n = len(self.dof_names)
        return np.asarray(x[:n], dtype=float)

    def velocities(self, x: np.ndarray) -> np.ndarray:
        """Generalised velocities, in the order of ``dof_names``."""
        n = len(self.dof_names)
        return np.asarray(x[n:2 * n], dtype=float)

    def efforts(self, x: np.ndarray, fc: float, fa: float) -> np.ndarray:
        """Net generalised force on each coordinate (N or N m); zeros when not defined."""
        return np.zeros(len(self.dof_names))

    def project(self, x: np.ndarray) -> np.ndarray:
        """Return ``x`` moved back onto the model's constraints (identity for ODE models)."""
        return x

    def linear_mck(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Return M, C, K when the model IS linear and time-invariant, else None.

        The integrator then steps it exactly (integrate.LinearStepper); a nonlinear or
        time-varying model returns None and is stepped by Runge-Kutta.
        """
        return None

    def in_linear_range(self, x: np.ndarray) -> bool:
        """Whether :meth:`linear_mck` describes the model at state ``x``.

        True everywhere for a linear model. A model that is linear only between limits
        (a lumped chain with modelled stroke ends) says False beyond them, and the
        exact stepper then takes the Runge-Kutta sub-steps of :meth:`rhs` instead.
        """
        return True

    def linearise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Return M, C, K of the model linearised at its working point, or None.

        Used by modal analysis (``panto modes``); defaults to :meth:`linear_mck`. Its
        coordinates are named by :attr:`linearised_names`.
        """
        return self.linear_mck()

    @property
    def linearised_names(self) -> tuple[str, ...]:
        """Names of the coordinates of :meth:`linearise` (default: ``dof_names``)."""
        return self.dof_names

    def set_speed(self, speed: float) -> None:  # noqa: B027 - optional hook, no-op default
        """Tell the model the train speed (m/s); only speed-dependent loads use it."""
