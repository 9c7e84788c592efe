"""The minimum-effort trajectory problem: cost, gradient and Hessian in the spline parameters
(paper Section II and eqs. [2], [6], [8], [9]; THEORY.md sections 5-6).

    J(theta) = integral_0^T [ tau^T W tau + user terms + soft limit penalties ] dt  (+ time penalty)

with q(t) a B-spline whose middle control points (and, for free final time, log T/T0) are
theta. Per quadrature sample the cost is a small function L(x, tau, T) of x = (q, qd, qdd),
differentiated by autodiff; the torques tau(x) and their derivatives come from the analytic
recursions (or their autodiff twins), and the chain rule is assembled per sample, vmapped over
the samples and summed:

    grad = sum_k U_k^T g_k,   Hess = sum_k U_k^T H_k U_k (+ the curvature of u_k(theta)),
    H_k = L_xx + L_xtau D + D^T L_taux + D^T L_tautau D + L_tau . d2tau/dx2,

where D = dtau/dx and the last term is the contracted second-order pass (dropped by
Gauss-Newton).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from . import derivatives as _derivs
from . import spline as _spline
from .dynamics import check_f_ext, inverse_dynamics
from .model import Model, instance_pytree as _pytree

__all__ = ["MinEffortProblem", "TreeDynamics", "CostTerm"]

CostTerm = Callable[[Array, Array, Array, Array, Array], Array]
"""A user cost density f(t, q, qd, qdd, tau) -> scalar, integrated over [0, T]."""

DERIVATIVES = ("analytic", "autodiff")
HESSIANS = ("exact", "gauss_newton")


def _check_derivatives(derivatives: str) -> None:
    if derivatives not in DERIVATIVES:
        raise ValueError(f"derivatives: expected one of {DERIVATIVES}, got {derivatives!r}")


@_pytree
class TreeDynamics:
    """Torques of an open chain or tree: tau = RNEA(q, qd, qdd) on every joint (eqs. [21]-[25]).

    The interface every dynamics the problem accepts provides (see also
    :class:`lie_opt.closed.ClosedChainDynamics`): ``num_coordinates`` (spline joints),
    ``num_torques``, ``torques``, ``torques_and_jacobian``, ``contracted_hessian``,
    ``full_state``, ``status``.
    """

    _leaves = ("model", "f_ext")

    def __init__(self, model: Model, f_ext: ArrayLike | None = None):
        self.model = model
        self.f_ext = check_f_ext(model, f_ext)

    @property
    def num_coordinates(self) -> int:
        return self.model.n

    @property
    def num_torques(self) -> int:
        return self.model.n

    @property
    def torque_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    def torques(self, q: Array, qd: Array, qdd: Array) -> Array:
        return inverse_dynamics(self.model, q, qd, qdd, self.f_ext)

    def torques_and_jacobian(self, q, qd, qdd, derivatives: str = "analytic"):
        """(tau (n,), dtau/dx (n, 3n)); analytic = jax.jacfwd of :meth:`torques` in x."""
        if derivatives == "analytic":
            return _derivs.first_order(self.model, q, qd, qdd, self.f_ext)
        return _torques_and_jacobian_autodiff(self, q, qd, qdd)

    def contracted_hessian(self, q, qd, qdd, lam, derivatives: str = "analytic") -> Array:
        """lam^T d2tau/dx2 (3n, 3n); analytic = jax.hessian(lambda x: lam @ tau(x))."""
        if derivatives == "analytic":
            return _derivs.inverse_dynamics_contracted_hessian(
                self.model, q, qd, qdd, lam, self.f_ext
            )
        return _contracted_hessian_autodiff(self, q, qd, qdd, lam)

    def full_state(self, q, qd, qdd):
        """All joints' (q, qd, qdd) and a status code (0 = fine) from the spline coordinates."""
        return q, qd, qdd, jnp.zeros((), jnp.int32)


def _split(x: Array, n: int) -> tuple[Array, Array, Array]:
    return x[:n], x[n : 2 * n], x[2 * n :]


def _torques_and_jacobian_autodiff(dyn, q, qd, qdd):
    n = q.shape[0]
    f = lambda x: dyn.torques(*_split(x, n))
    x = jnp.concatenate([q, qd, qdd])
    return f(x), jax.jacfwd(f)(x)


def _contracted_hessian_autodiff(dyn, q, qd, qdd, lam):
    n = q.shape[0]
    x = jnp.concatenate([q, qd, qdd])
    return jax.hessian(lambda x: lam @ dyn.torques(*_split(x, n)))(x)


def _boundary(name: str, value: ArrayLike, n: int) -> Array:
    """(n,) -> (3, n) with zero qd, qdd; (3, n) as is; anything else raises naming ``name``."""
    a = jnp.asarray(value, dtype=float)
    if a.shape == (n,):
        a = jnp.concatenate([a[None], jnp.zeros((2, n), a.dtype)])
    if a.shape != (3, n):
        raise ValueError(f"{name}: expected shape ({n},) or (3, {n}) = (q, qd, qdd), got {a.shape}")
    return a


@_pytree
class MinEffortProblem:
    """Minimum-effort motion between two states (paper Section II), B-spline parametrized.

    Args:
      model: a :class:`lie_opt.Model` (a closed chain if it has loop closures).
      start, goal: (n,) positions or (3, n) rows (q, qd, qdd) at t = 0 and t = T, of the spline
        coordinates (every joint for trees; the independent joints for closed chains).
      duration: T > 0 (the initial value when ``free_time``).
      num_control_points, degree, nodes_per_span: the spline (eqs. [5]-[7]) and quadrature.
      weight: W, (m,) diagonal or (m, m) positive definite, for tau^T W tau (default identity).
      terms: extra cost densities f(t, q, qd, qdd, tau) -> scalar, integrated over time.
      free_time: optimize the duration too, T = duration * exp(theta[-1]), with cost
        ``time_weight * T`` added (the paper's suggestion, [24]).
      torque_limits: (m,) |tau_i| bounds, enforced softly by ``limit_weight * relu(|tau| - lim)^2``.
      joint_limits: use the model's joint ranges as soft bounds on q (same penalty).
      dynamics: override the torque model (default: TreeDynamics for trees, and
        ClosedChainDynamics for models with loops, with ``closed_kwargs``).
    """

    _leaves = (
        "dynamics", "spline", "start", "goal", "duration", "weight", "time_weight",
        "torque_limits", "joint_range", "limit_weight",
    )

    def __init__(
        self,
        model: Model,
        start: ArrayLike,
        goal: ArrayLike,
        duration: float,
        num_control_points: int = 9,
        degree: int = 3,
        *,
        nodes_per_span: int = 4,
        weight: ArrayLike | None = None,
        terms: Sequence[CostTerm] = (),
        free_time: bool = False,
        time_weight: float = 0.0,
        torque_limits: ArrayLike | None = None,
        joint_limits: bool = False,
        limit_weight: float = 1e4,
        f_ext: ArrayLike | None = None,
        dynamics=None,
        **closed_kwargs,
    ):
        if dynamics is None:
            if model.is_closed:
                from .closed import ClosedChainDynamics

                dynamics = ClosedChainDynamics(model, **closed_kwargs)
            else:
                if closed_kwargs:
                    raise ValueError(f"unexpected arguments for an open chain: {sorted(closed_kwargs)}")
                dynamics = TreeDynamics(model, f_ext)
        self.dynamics = dynamics
        n, m = dynamics.num_coordinates, dynamics.num_torques
        self.spline = _spline.make_spline(num_control_points, degree, nodes_per_span)
        self.start = _boundary("start", start, n)
        self.goal = _boundary("goal", goal, n)
        for name, a in (("start", self.start), ("goal", self.goal)):
            if not bool(jnp.all(jnp.isfinite(a))):
                raise ValueError(f"{name}: contains NaN or inf")
        T = float(duration)
        if not np.isfinite(T) or T <= 0:
            raise ValueError(f"duration: must be a positive finite number, got {duration}")
        self.duration = jnp.asarray(T)
        if weight is None:
            weight = jnp.eye(m)
        weight = jnp.asarray(weight, dtype=float)
        if weight.shape == (m,):
            weight = jnp.diag(weight)
        if weight.shape != (m, m):
            raise ValueError(f"weight: expected shape ({m},) or ({m}, {m}), got {weight.shape}")
        w_np = np.asarray(weight)
        if not np.allclose(w_np, w_np.T) or np.linalg.eigvalsh(0.5 * (w_np + w_np.T))[0] <= 0:
            raise ValueError("weight: W must be symmetric positive definite")
        self.weight = weight
        self.terms = tuple(terms)
        for i, f in enumerate(self.terms):
            if not callable(f):
                raise ValueError(f"terms[{i}]: expected a callable f(t, q, qd, qdd, tau)")
        self.free_time = bool(free_time)
        self.time_weight = jnp.asarray(float(time_weight))
        if torque_limits is None:
            torque_limits = jnp.full(m, jnp.inf)
        self.torque_limits = jnp.asarray(torque_limits, dtype=float)
        if self.torque_limits.shape != (m,) or bool(jnp.any(self.torque_limits <= 0)):
            raise ValueError(f"torque_limits: expected ({m},) positive bounds")
        rng = jnp.tile(jnp.array([-jnp.inf, jnp.inf]), (n, 1))
        if joint_limits:
            rng = jnp.asarray(getattr(dynamics, "coordinate_range", model.joint_range))
        self.joint_range = rng
        self.limit_weight = jnp.asarray(float(limit_weight))

    # ------------------------------------------------------------------ parameters
    @property
    def num_coordinates(self) -> int:
        return self.dynamics.num_coordinates

    @property
    def num_params(self) -> int:
        return self.spline.num_free * self.num_coordinates + int(self.free_time)

    def with_boundary(self, start=None, goal=None, duration=None) -> "MinEffortProblem":
        """The same problem with other boundary states / duration (traceable: used by vmap)."""
        new = jax.tree_util.tree_map(lambda x: x, self)
        n = self.num_coordinates
        if start is not None:
            object.__setattr__(new, "start", _boundary("start", start, n))
        if goal is not None:
            object.__setattr__(new, "goal", _boundary("goal", goal, n))
        if duration is not None:
            object.__setattr__(new, "duration", jnp.asarray(duration, dtype=float))
        return new

    def unpack(self, theta: Array) -> tuple[Array, Array]:
        """theta -> (free control points (K - 6, n), duration T)."""
        n, kf = self.num_coordinates, self.spline.num_free
        free = theta[: kf * n].reshape(kf, n)
        T = self.duration * jnp.exp(theta[-1]) if self.free_time else self.duration
        return free, T

    def initial_guess(self) -> Array:
        """The straight line between start and goal (Greville points), and T = duration."""
        free = _spline.linear_guess(self.spline, self.start, self.goal).reshape(-1)
        return jnp.concatenate([free, jnp.zeros(1)]) if self.free_time else free

    def control_points(self, theta: Array) -> Array:
        free, T = self.unpack(theta)
        return _spline.control_points(self.spline, free, self.start, self.goal, T)

    def trajectory(self, theta: Array, basis: Array | None = None):
        """(q, qd, qdd) of the spline coordinates, each (M, n), at the quadrature nodes or at the
        normalized times of ``basis`` (from :func:`lie_opt.spline.basis_at`)."""
        _, T = self.unpack(theta)
        return _spline.evaluate(self.spline, self.control_points(theta), T, basis)

    # ------------------------------------------------------------------ the cost
    def _density(self, t, x, tau):
        """Integrand L(t, x, tau) (without the factor T w_k)."""
        n = self.num_coordinates
        q, qd, qdd = _split(x, n)
        val = tau @ self.weight @ tau
        for f in self.terms:
            val = val + f(t, q, qd, qdd, tau)
        relu2 = lambda z: jnp.sum(jnp.where(z > 0, z, 0.0) ** 2)
        finite = jnp.isfinite(self.torque_limits)
        lim = jnp.where(finite, self.torque_limits, 1.0)
        val = val + self.limit_weight * relu2(jnp.where(finite, jnp.abs(tau) - lim, 0.0))
        lo, hi = self.joint_range[:, 0], self.joint_range[:, 1]
        val = val + self.limit_weight * (
            relu2(jnp.where(jnp.isfinite(hi), q - jnp.where(jnp.isfinite(hi), hi, 0.0), 0.0))
            + relu2(jnp.where(jnp.isfinite(lo), jnp.where(jnp.isfinite(lo), lo, 0.0) - q, 0.0))
        )
        return val

    def _samples(self, theta):
        """u_k = (x_k, T) for every quadrature node: (N, 3n + 1)."""
        q, qd, qdd = self.trajectory(theta)
        _, T = self.unpack(theta)
        N = q.shape[0]
        return jnp.concatenate([q, qd, qdd, jnp.broadcast_to(T, (N, 1))], axis=1)

    def _sample_cost(self, s, w, u, tau):
        """T w_k L(T s_k, x_k, tau_k): the contribution of one quadrature node."""
        x, T = u[:-1], u[-1]
        return T * w * self._density(T * s, x, tau)

    def _fixed_cost(self, theta):
        _, T = self.unpack(theta)
        return self.time_weight * T if self.free_time else jnp.zeros((), theta.dtype)

    def cost(self, theta: Array) -> Array:
        """J(theta) (eq. [2]), by Gauss-Legendre quadrature."""
        U = self._samples(theta)
        n = self.num_coordinates
        tau = jax.vmap(lambda u: self.dynamics.torques(*_split(u[:-1], n)))(U)
        per = jax.vmap(self._sample_cost)(self.spline.nodes, self.spline.weights, U, tau)
        return jnp.sum(per) + self._fixed_cost(theta)

    def cost_and_grad(self, theta: Array, derivatives: str = "analytic"):
        """(J, grad J): per sample g_u = [L_x + D^T L_tau; L_T], then grad = sum U_k^T g_u."""
        _check_derivatives(derivatives)
        J, g, _ = self._assemble(theta, derivatives, hessian=None)
        return J, g

    def cost_grad_hessian(
        self, theta: Array, derivatives: str = "analytic", hessian: str = "exact"
    ):
        """(J, grad J, Hess J) (THEORY.md section 6); ``hessian="gauss_newton"`` drops the
        second-order torque term L_tau . d2tau/dx2."""
        _check_derivatives(derivatives)
        if hessian not in HESSIANS:
            raise ValueError(f"hessian: expected one of {HESSIANS}, got {hessian!r}")
        return self._assemble(theta, derivatives, hessian)

    def _assemble(self, theta, derivatives, hessian):
        n = self.num_coordinates
        U_of = lambda th: self._samples(th)
        U = U_of(theta)
        dU = jax.jacfwd(U_of)(theta)  # (N, 3n + 1, P); linear maps of the spline

        def per_sample(s, w, u):
            x = u[:-1]
            tau, D = self.dynamics.torques_and_jacobian(*_split(x, n), derivatives)
            m = tau.shape[0]
            z = jnp.concatenate([x, tau, u[-1:]])
            L = lambda z: self._sample_cost(s, w, jnp.concatenate([z[: 3 * n], z[-1:]]), z[3 * n : 3 * n + m])
            val, dz = jax.value_and_grad(L)(z)
            Lx, Lt, LT = dz[: 3 * n], dz[3 * n : 3 * n + m], dz[-1:]
            g_u = jnp.concatenate([Lx + D.T @ Lt, LT])
            if hessian is None:
                return val, g_u, None
            Hz = jax.hessian(L)(z)
            # Map z = (x, tau(x), T) -> u = (x, T): dz/du = [[I, 0], [D, 0], [0, 1]].
            E = jnp.zeros((3 * n + m + 1, 3 * n + 1), x.dtype)
            E = E.at[: 3 * n, : 3 * n].set(jnp.eye(3 * n, dtype=x.dtype))
            E = E.at[3 * n : 3 * n + m, : 3 * n].set(D)
            E = E.at[-1, -1].set(1.0)
            H_u = E.T @ Hz @ E
            if hessian == "exact":
                H2 = self.dynamics.contracted_hessian(*_split(x, n), Lt, derivatives)
                H_u = H_u.at[: 3 * n, : 3 * n].add(H2)
            return val, g_u, H_u

        vals, G, H = jax.vmap(per_sample)(self.spline.nodes, self.spline.weights, U)
        fixed, g_fixed = jax.value_and_grad(self._fixed_cost)(theta)
        J = jnp.sum(vals) + fixed
        grad = jnp.einsum("kup,ku->p", dU, G) + g_fixed
        if hessian is None:
            return J, grad, None
        Hess = jnp.einsum("kup,kuv,kvq->pq", dU, H, dU)
        if self.free_time:
            # Curvature of the samples in theta (through T only): d2/dtheta2 of sum_k g_k . u_k.
            G_const = jax.lax.stop_gradient(G)
            Hess = Hess + jax.hessian(lambda th: jnp.sum(G_const * U_of(th)))(theta)
            Hess = Hess + jax.hessian(self._fixed_cost)(theta)
        return J, grad, 0.5 * (Hess + Hess.T)

    # ------------------------------------------------------------------ results
    def sample(self, theta: Array, t: ArrayLike):
        """On physical times t (M,): dict of the spline coordinates' q, qd, qdd, all joints'
        q_all, qd_all, qdd_all (closed chains), and the torques. Call outside jit (t is a grid)."""
        _, T = self.unpack(theta)
        s = np.clip(np.asarray(t, dtype=float) / float(T), 0.0, 1.0)
        basis = jnp.asarray(_spline.basis_at(self.spline, s))
        q, qd, qdd = self.trajectory(theta, basis)
        tau = jax.vmap(self.dynamics.torques)(q, qd, qdd)
        qa, qda, qdda, status = jax.vmap(self.dynamics.full_state)(q, qd, qdd)
        return dict(t=np.asarray(t), q=q, qd=qd, qdd=qdd, tau=tau, q_all=qa, qd_all=qda, qdd_all=qdda,
                    status=status)

