"""Autodiff twins of every analytic derivative pass (docs/dynamics.md §7).

Each function has the signature of its analytic counterpart and is the reference the analytic
recursions are tested against: plain ``jax.jacfwd`` / ``jax.jacfwd(jax.grad)`` of the torques, either of
:func:`lie_opt.inverse_dynamics` or of any :class:`lie_opt.Dynamics` (trees and closed chains).
Written for one state; batch with ``jax.vmap``.

Axis order: x = concat(q, qd, qdd) of length 3n; second-derivative tensors are
``d2tau[i, a, b] = d^2 tau_i / dx_a dx_b``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from .dynamics import check_state, inverse_dynamics
from .model import Model

if TYPE_CHECKING:
    from .interface import Dynamics

__all__ = [
    "inverse_dynamics_derivatives_autodiff",
    "inverse_dynamics_second_derivatives_autodiff",
    "inverse_dynamics_contracted_hessian_autodiff",
    "torques_and_jacobian",
    "contracted_hessian",
]


def _tau_of_x(model: Model, f_ext: ArrayLike | None):
    n = model.n

    def tau(x: Array) -> Array:
        return inverse_dynamics(model, x[:n], x[n : 2 * n], x[2 * n :], f_ext)

    return tau


def inverse_dynamics_derivatives_autodiff(
    model: Model, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, f_ext: ArrayLike | None = None
) -> tuple[Array, Array, Array]:
    """``jax.jacfwd(inverse_dynamics, argnums=(1, 2, 3))``: (dtau_dq, dtau_dqd, dtau_dqdd), each
    (n, n) with [i, k] = d tau_i / d (q|qd|qdd)_k."""
    q, qd, qdd = check_state(model, q=q, qd=qd, qdd=qdd)
    return jax.jacfwd(inverse_dynamics, argnums=(1, 2, 3))(model, q, qd, qdd, f_ext)


def inverse_dynamics_second_derivatives_autodiff(
    model: Model, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, f_ext: ArrayLike | None = None
) -> Array:
    """``jax.jacfwd(jax.jacfwd(tau))(x)`` with tau(x) = inverse_dynamics at x = concat(q, qd, qdd):
    (n, 3n, 3n), [i, a, b] = d^2 tau_i / dx_a dx_b."""
    q, qd, qdd = check_state(model, q=q, qd=qd, qdd=qdd)
    x = jnp.concatenate([q, qd, qdd])
    return jax.jacfwd(jax.jacfwd(_tau_of_x(model, f_ext)))(x)


def inverse_dynamics_contracted_hessian_autodiff(
    model: Model,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    lam: ArrayLike,
    f_ext: ArrayLike | None = None,
) -> Array:
    """The Hessian of lam . tau(x), forward over reverse (:func:`scalar_hessian`): (3n, 3n) =
    sum_i lam_i d^2 tau_i / dx^2."""
    q, qd, qdd, lam = check_state(model, q=q, qd=qd, qdd=qdd, lam=lam)
    x = jnp.concatenate([q, qd, qdd])
    tau = _tau_of_x(model, f_ext)
    return scalar_hessian(lambda x: lam @ tau(x))(x)


def scalar_hessian(f: Callable[[Array], Array]) -> Callable[[Array], Array]:
    """``jax.jacfwd(jax.grad(f))``: the Hessian of a scalar f, forward over reverse as
    ``jax.hessian`` computes it, without ``jax.jacrev``'s vmap over a one-element cotangent
    basis."""
    return jax.jacfwd(jax.grad(f))


def _split(x: Array, nc: int) -> tuple[Array, Array, Array]:
    return x[:nc], x[nc : 2 * nc], x[2 * nc :]


def torques_and_jacobian(dyn: "Dynamics", q: Array, qd: Array, qdd: Array) -> tuple[Array, Array]:
    """``jax.jacfwd`` of ``dyn.torques`` in x = concat(q, qd, qdd): (tau (m,), D (m, 3 nc))."""
    nc = q.shape[0]
    f = lambda x: dyn.torques(*_split(x, nc))
    x = jnp.concatenate([q, qd, qdd])
    return f(x), jax.jacfwd(f)(x)


def contracted_hessian(dyn: "Dynamics", q: Array, qd: Array, qdd: Array, lam: Array) -> Array:
    """The Hessian of lam . dyn.torques(x), forward over reverse (:func:`scalar_hessian`): (3 nc, 3 nc)."""
    nc = q.shape[0]
    x = jnp.concatenate([q, qd, qdd])
    return scalar_hessian(lambda x: lam @ dyn.torques(*_split(x, nc)))(x)
