"""Torques of open chains and trees, as a :class:`~lie_opt.Dynamics` (paper eqs. [21]-[25])."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from . import autodiff
from .derivatives import (_torques_jacobian_contracted, first_order,
                          inverse_dynamics_contracted_hessian)
from .dynamics import check_f_ext, inverse_dynamics
from .interface import Dynamics, check_derivatives
from .model import Model
from .pytree import pytree_dataclass, set_fields
from .status import Status

__all__ = ["TreeDynamics"]


@pytree_dataclass
class TreeDynamics(Dynamics):
    """tau = RNEA(q, qd, qdd) on every joint of a tree (every joint a coordinate and a torque).

    Args:
      model: a :class:`lie_opt.Model` without loop closures.
      f_ext: optional (n, 6) constant wrenches on the links, each in its link's frame.
    """

    model: Model
    f_ext: Array | None

    def __init__(self, model: Model, f_ext: ArrayLike | None = None):
        if model.is_closed:
            raise ValueError("model: has loop closures; use ClosedChainDynamics")
        set_fields(self, model=model, f_ext=check_f_ext(model, f_ext))

    @property
    def num_coordinates(self) -> int:
        return self.model.n

    @property
    def num_torques(self) -> int:
        return self.model.n

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    @property
    def torque_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    @property
    def coordinate_range(self) -> Array:
        return self.model.joint_range

    def torques(self, q: Array, qd: Array, qdd: Array) -> Array:
        return inverse_dynamics(self.model, q, qd, qdd, self.f_ext)

    def torques_and_jacobian(self, q, qd, qdd, derivatives: str = "analytic"):
        check_derivatives(derivatives)
        if derivatives == "analytic":
            return first_order(self.model, q, qd, qdd, self.f_ext)
        return autodiff.torques_and_jacobian(self, q, qd, qdd)

    def contracted_hessian(self, q, qd, qdd, lam, derivatives: str = "analytic") -> Array:
        check_derivatives(derivatives)
        if derivatives == "analytic":
            return inverse_dynamics_contracted_hessian(self.model, q, qd, qdd, lam, self.f_ext)
        return autodiff.contracted_hessian(self, q, qd, qdd, lam)

    def torques_jacobian_and_hessian(self, q, qd, qdd, torque_weights, derivatives: str = "analytic"):
        """Analytic: the torques, their Jacobian and the contracted Hessian from one set of
        world-frame terms (the poses' walk, link twists, inertias and subtree sums formed
        once)."""
        check_derivatives(derivatives)
        if derivatives == "analytic":
            return _torques_jacobian_contracted(self.model, q, qd, qdd, torque_weights, self.f_ext)
        return super().torques_jacobian_and_hessian(q, qd, qdd, torque_weights, derivatives)

    def full_state(self, q, qd, qdd):
        return q, qd, qdd, jnp.asarray(Status.CONVERGED, jnp.int32)

    def closure_status(self, q, qd, qdd) -> Array:
        return jnp.asarray(Status.CONVERGED, jnp.int32)

