"""The interface between a problem and its torque model: :class:`Dynamics`.

A problem's spline coordinates are x = (q, qd, qdd) of ``num_coordinates`` joints (every joint
of a tree; the independent joints of a closed chain); a dynamics maps them to ``num_torques``
actuator torques, with exact first and contracted second derivatives. The cost assembly, the
solvers and the plots use nothing else (docs/optimization.md §2).
"""

from __future__ import annotations

import abc

from typing import TYPE_CHECKING, Callable

from jax import Array

if TYPE_CHECKING:
    from .model import Model

__all__ = ["Dynamics", "DERIVATIVES", "check_derivatives"]

DERIVATIVES = ("analytic", "autodiff")


def check_derivatives(value: str, name: str = "derivatives") -> None:
    """Raise a ValueError naming the argument ``name`` unless ``value`` is "analytic" or
    "autodiff"."""
    if value not in DERIVATIVES:
        raise ValueError(f"{name}: expected one of {DERIVATIVES}, got {value!r}")


class Dynamics(abc.ABC):
    """Torques of a mechanism as functions of its spline coordinates; written for one state.

    ``q``, ``qd``, ``qdd`` are (nc,) with nc = ``num_coordinates``; torques are (m,) with
    m = ``num_torques``; x = concat(q, qd, qdd) is (3 nc,). Every implementation also has a
    ``model`` field: the :class:`lie_opt.Model` (the spanning tree, for closed chains).
    """

    model: "Model"

    @property
    @abc.abstractmethod
    def num_coordinates(self) -> int:
        """nc: joints the spline parametrizes."""

    @property
    @abc.abstractmethod
    def num_torques(self) -> int:
        """m: actuator torques."""

    @property
    @abc.abstractmethod
    def coordinate_names(self) -> tuple[str, ...]:
        """Names of the nc coordinates (joint names)."""

    @property
    @abc.abstractmethod
    def torque_names(self) -> tuple[str, ...]:
        """Names of the m actuated joints."""

    @property
    @abc.abstractmethod
    def coordinate_range(self) -> Array:
        """(nc, 2) lower and upper bounds of the coordinates (+-inf where unbounded)."""

    @abc.abstractmethod
    def torques(self, q: Array, qd: Array, qdd: Array) -> Array:
        """tau (m,)."""

    @abc.abstractmethod
    def torques_and_jacobian(
        self, q: Array, qd: Array, qdd: Array, derivatives: str = "analytic"
    ) -> tuple[Array, Array]:
        """(tau (m,), dtau/dx (m, 3 nc)); "autodiff" gives ``jax.jacfwd`` of :meth:`torques`."""

    @abc.abstractmethod
    def contracted_hessian(
        self, q: Array, qd: Array, qdd: Array, lam: Array, derivatives: str = "analytic"
    ) -> Array:
        """lam . d2tau/dx2 (3 nc, 3 nc) for lam (m,); "autodiff" gives ``jax.jacfwd(jax.grad(lam . tau))``."""

    def torques_jacobian_and_hessian(
        self,
        q: Array,
        qd: Array,
        qdd: Array,
        torque_weights: Callable[[Array, Array], Array],
        derivatives: str = "analytic",
    ) -> tuple[Array, Array, Array]:
        """(tau, dtau/dx, lam . d2tau/dx2) with lam = torque_weights(tau, dtau/dx) (m,): the
        cost Hessian's per-sample terms in one call, so that an implementation can share the
        work of its first- and second-order passes (closed chains do)."""
        tau, D = self.torques_and_jacobian(q, qd, qdd, derivatives)
        return tau, D, self.contracted_hessian(q, qd, qdd, torque_weights(tau, D), derivatives)

    def torques_and_state(
        self, q: Array, qd: Array, qdd: Array
    ) -> tuple[Array, tuple[Array, Array, Array, Array]]:
        """(:meth:`torques`, :meth:`full_state`) of one sample in one call, so that an
        implementation can share their work (a closed chain solves its dependent joints once)."""
        return self.torques(q, qd, qdd), self.full_state(q, qd, qdd)

    @abc.abstractmethod
    def full_state(self, q: Array, qd: Array, qdd: Array) -> tuple[Array, Array, Array, Array]:
        """Every joint's (q, qd, qdd), each (n,), and this sample's :class:`Status` (int32;
        ``CONVERGED`` unless a closed chain's loops failed to close)."""

    @abc.abstractmethod
    def closure_status(self, q: Array, qd: Array, qdd: Array) -> Array:
        """The worst sample :class:`Status` over samples (N, nc), a scalar int32."""
