"""The minimum-effort trajectory problem: cost, gradient and Hessian in the spline parameters
(docs/optimization.md §1-§2; paper Section II and eqs. [2], [6], [8], [9]).

    J(theta) = integral_0^T [ tau^T W tau + user terms + soft limit penalties ] dt  (+ time penalty)

with q(t) a B-spline whose middle control points (and, for free final time, log T/T0) are
theta. Per quadrature sample the cost is a small function L(x, tau, T) of x = (q, qd, qdd),
differentiated by autodiff; the torques tau(x) and their derivatives come from the problem's
:class:`~lie_opt.Dynamics`, and the chain rule is assembled per sample, vmapped over the
samples and summed.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from . import spline as _spline
from .autodiff import scalar_hessian
from .cache import stored_jit
from .checks import check_nonnegative, check_weight
from .closed_dynamics import ClosedChainDynamics
from .interface import Dynamics, check_derivatives
from .model import Model
from .pytree import device_array, pytree_dataclass, replace, set_fields, static_field
from .tree_dynamics import TreeDynamics

__all__ = ["MinEffortProblem", "CostTerm"]

CostTerm = Callable[[Array, Array, Array, Array, Array], Array]
"""A user cost density f(t, q, qd, qdd, tau) -> scalar, integrated over [0, T]."""

HESSIANS = ("exact", "gauss_newton")


def _split(x: Array, n: int) -> tuple[Array, Array, Array]:
    return x[:n], x[n : 2 * n], x[2 * n :]


def _real_array(name: str, value, xp):
    """``value`` as a float array of ``xp`` (numpy or jax.numpy); None, strings, complex and
    ragged lists raise naming ``name``."""
    try:
        if value is None or isinstance(value, str) or np.iscomplexobj(value):
            raise TypeError(repr(value))
        return xp.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected real numbers, got {str(e)[:80]}") from None


def _boundary(name: str, value: ArrayLike, n: int) -> Array:
    """(n,) -> (3, n) with zero qd, qdd; (3, n) as is; anything else raises naming ``name``.
    Concrete values must be finite (traced ones are checked by the solver's status)."""
    traced = isinstance(value, jax.core.Tracer)
    xp = jnp if traced else np  # concrete values: numpy, no op-by-op dispatch
    a = _real_array(name, value, xp)
    if a.shape == (n,):
        a = xp.concatenate([a[None], xp.zeros((2, n), a.dtype)])
    if a.shape != (3, n):
        raise ValueError(f"{name}: expected shape ({n},) or (3, {n}) = (q, qd, qdd), got {a.shape}")
    if not traced and not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return device_array(a)


def _duration(name: str, value: ArrayLike) -> Array:
    """A scalar duration; a concrete one must be positive and finite."""
    T = _real_array(name, value, jnp)
    if T.shape != ():
        raise ValueError(f"{name}: expected a scalar, got shape {T.shape}")
    if not isinstance(T, jax.core.Tracer) and not (np.isfinite(float(T)) and float(T) > 0):
        raise ValueError(f"{name}: must be a positive finite number, got {float(T)}")
    return T


@pytree_dataclass
class MinEffortProblem:
    """Minimum-effort motion between two states (paper Section II), B-spline parametrized.

    Args:
      model: a :class:`lie_opt.Model` (a closed chain if it has loop closures).
      start, goal: (nc,) positions or (3, nc) rows (q, qd, qdd) at t = 0 and t = T, of the
        spline coordinates (every joint for trees; the independent joints for closed chains).
      duration: T > 0 (the initial value when ``free_time``).
      num_control_points, degree, nodes_per_span: the spline (eqs. [5]-[7]) and quadrature;
        at least 6 control points (three fixed by each boundary); with exactly 6 the spline has
        no free parameters and a solve returns it, converged at iteration 0.
      weight: W, (m,) diagonal or (m, m) positive definite, for tau^T W tau (default identity).
      terms: extra cost densities f(t, q, qd, qdd, tau) -> scalar, integrated over time.
      free_time: optimize the duration too, T = duration * exp(theta[-1]), with cost
        ``time_weight * T`` added.
      torque_limits: (m,) |tau_i| bounds, enforced softly by ``limit_weight * relu(|tau| - lim)^2``.
      joint_limits: use the coordinates' ranges as soft bounds on q (same penalty).
      f_ext: optional (n, 6) constant wrenches on the links (each in its link's frame).
      dynamics: a :class:`lie_opt.Dynamics` to use instead of the default (a
        :class:`TreeDynamics` for trees, a :class:`ClosedChainDynamics` with ``closed_kwargs``
        for models with loops).
    """

    dynamics: Dynamics
    spline: _spline.Spline
    start: Array  # (3, nc)
    goal: Array  # (3, nc)
    duration: Array  # ()
    weight: Array  # (m, m)
    time_weight: Array  # ()
    torque_limits: Array  # (m,), inf where unbounded
    joint_range: Array  # (nc, 2)
    limit_weight: Array  # ()
    terms: tuple[CostTerm, ...] = static_field()
    free_time: bool = static_field()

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
        dynamics: Dynamics | None = None,
        **closed_kwargs,
    ):
        if dynamics is None:
            if not isinstance(model, Model):
                raise ValueError(f"model: expected a lie_opt.Model, got {type(model).__name__}")
            if model.is_closed:
                dynamics = ClosedChainDynamics(model, f_ext=f_ext, **closed_kwargs)
            else:
                if closed_kwargs:
                    raise ValueError(f"unexpected arguments for an open chain: {sorted(closed_kwargs)}")
                dynamics = TreeDynamics(model, f_ext)
        else:
            if not isinstance(dynamics, Dynamics):
                raise ValueError(f"dynamics: expected a lie_opt.Dynamics, got {type(dynamics).__name__}")
            if f_ext is not None or closed_kwargs:
                raise ValueError("dynamics: give f_ext and closed-chain options to the dynamics itself")
        n, m = dynamics.num_coordinates, dynamics.num_torques
        if callable(terms) or isinstance(terms, str) or not isinstance(terms, Sequence):
            raise ValueError("terms: expected a sequence of callables f(t, q, qd, qdd, tau)")
        for name, flag in (("free_time", free_time), ("joint_limits", joint_limits)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{name}: expected True or False, got {flag!r}")
        for i, f in enumerate(terms):
            if not callable(f):
                raise ValueError(f"terms[{i}]: expected a callable f(t, q, qd, qdd, tau)")
        if torque_limits is None:
            torque_limits = np.full(m, np.inf)
        torque_limits = np.asarray(torque_limits, dtype=float)
        if torque_limits.shape != (m,) or np.any(~(torque_limits > 0)):
            raise ValueError(f"torque_limits: expected ({m},) positive bounds")
        rng = np.tile([-np.inf, np.inf], (n, 1))
        set_fields(
            self,
            dynamics=dynamics,
            spline=_spline.make_spline(num_control_points, degree, nodes_per_span),
            start=_boundary("start", start, n),
            goal=_boundary("goal", goal, n),
            duration=_duration("duration", duration),
            weight=device_array(check_weight("weight", weight, m)),
            time_weight=jnp.asarray(float(check_nonnegative("time_weight", time_weight))),
            torque_limits=device_array(torque_limits),
            joint_range=device_array(dynamics.coordinate_range) if joint_limits else device_array(rng),
            limit_weight=jnp.asarray(float(check_nonnegative("limit_weight", limit_weight))),
            terms=tuple(terms),
            free_time=bool(free_time),
        )

    # ------------------------------------------------------------------ parameters
    @property
    def num_coordinates(self) -> int:
        return self.dynamics.num_coordinates

    @property
    def num_params(self) -> int:
        return self.spline.num_free * self.num_coordinates + int(self.free_time)

    def with_boundary(self, start=None, goal=None, duration=None) -> "MinEffortProblem":
        """The same problem with other boundary states or duration (traceable: used by vmap);
        concrete values are checked as the constructor checks them."""
        n, changes = self.num_coordinates, {}
        if start is not None:
            changes["start"] = _boundary("start", start, n)
        if goal is not None:
            changes["goal"] = _boundary("goal", goal, n)
        if duration is not None:
            changes["duration"] = _duration("duration", duration)
        return replace(self, **changes)

    def with_weight(self, weight: ArrayLike) -> "MinEffortProblem":
        """The same problem with effort weight W ((m,) or (m, m)); concrete values are checked
        as the constructor checks them, traced ones taken as given (to differentiate in W)."""
        m = self.dynamics.num_torques
        if isinstance(weight, jax.core.Tracer):
            W = jnp.diag(weight) if weight.shape == (m,) else weight
            if W.shape != (m, m):
                raise ValueError(f"weight: expected shape ({m},) or ({m}, {m}), got {weight.shape}")
        else:
            W = jnp.asarray(check_weight("weight", weight, m))
        return replace(self, weight=W)

    def with_model(self, model: Model) -> "MinEffortProblem":
        """The same problem on ``model``, a model of the same structure with other numbers (e.g.
        traced inertias or home frames, to differentiate a solve with respect to them). Not
        re-validated; build time choices (a closed chain's rows and reference) are kept."""
        old = self.dynamics.model
        if jax.tree_util.tree_structure(model) != jax.tree_util.tree_structure(old):
            raise ValueError("model: expected a model of the problem's structure (use model.replace)")
        return replace(self, dynamics=replace(self.dynamics, model=model))

    def unpack(self, theta: Array) -> tuple[Array, Array]:
        """theta -> (free control points (K - 6, n), duration T)."""
        n, kf = self.num_coordinates, self.spline.num_free
        free = theta[: kf * n].reshape(kf, n)
        T = self.duration * jnp.exp(theta[-1]) if self.free_time else self.duration
        return free, T

    def initial_guess(self) -> Array:
        """Free control points on the straight line from start to goal (its values at the Greville
        points; the boundary control points follow from start and goal), and T = duration."""
        free = _spline.linear_guess(self.spline, self.start, self.goal).reshape(-1)
        return jnp.concatenate([free, jnp.zeros(1, free.dtype)]) if self.free_time else free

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
        check_derivatives(derivatives)
        J, g, _ = self._assemble(theta, derivatives, hessian=None)
        return J, g

    def cost_grad_hessian(
        self, theta: Array, derivatives: str = "analytic", hessian: str = "exact"
    ):
        """(J, grad J, Hess J) (docs/optimization.md §2); ``hessian="gauss_newton"`` drops the
        second-order torque term L_tau . d2tau/dx2."""
        check_derivatives(derivatives)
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
            L = lambda z: self._sample_cost(s, w, jnp.concatenate([z[: 3 * n], z[-1:]]), z[3 * n : -1])
            z_of = lambda tau: jnp.concatenate([x, tau, u[-1:]])
            torque_weights = lambda tau, D: jax.grad(L)(z_of(tau))[3 * n : -1]  # L_tau
            if hessian == "exact":
                tau, D, H2 = self.dynamics.torques_jacobian_and_hessian(
                    *_split(x, n), torque_weights, derivatives
                )
            else:
                tau, D = self.dynamics.torques_and_jacobian(*_split(x, n), derivatives)
            m = tau.shape[0]
            z = z_of(tau)
            val, dz = jax.value_and_grad(L)(z)
            Lx, Lt, LT = dz[: 3 * n], dz[3 * n : 3 * n + m], dz[-1:]
            g_u = jnp.concatenate([Lx + D.T @ Lt, LT])
            if hessian is None:
                return val, g_u, None
            Hz = scalar_hessian(L)(z)
            # Map z = (x, tau(x), T) -> u = (x, T): dz/du = [[I, 0], [D, 0], [0, 1]].
            zeros = lambda r, c: jnp.zeros((r, c), x.dtype)
            E = jnp.block([[jnp.eye(3 * n, dtype=x.dtype), zeros(3 * n, 1)], [D, zeros(m, 1)],
                           [zeros(1, 3 * n), jnp.ones((1, 1), x.dtype)]])
            H_u = E.T @ Hz @ E
            if hessian == "exact":
                H_u = H_u + jnp.pad(H2, [(0, 1), (0, 1)])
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
            Hess = Hess + scalar_hessian(lambda th: jnp.sum(G_const * U_of(th)))(theta)
            Hess = Hess + scalar_hessian(self._fixed_cost)(theta)
        return J, grad, 0.5 * (Hess + Hess.T)

    # ------------------------------------------------------------------ results
    def sample(self, theta: ArrayLike, t: ArrayLike, hold: bool = False) -> dict[str, np.ndarray]:
        """The motion of parameters theta (P,) on physical times t (M,) in [0, T], as numpy
        arrays: t; q, qd, qdd (M, nc) of the spline coordinates; tau (M, m); q_all, qd_all,
        qdd_all (M, n) of every joint; status (M,) per sample. ``hold``: times past T give the
        end of the motion (to draw motions of different durations on one time axis); without
        it they are an error. One jitted evaluation (the grid is padded to a multiple of 256
        samples, so every grid reuses one compiled program); call outside jit."""
        theta = jnp.asarray(theta)
        t = np.asarray(t, dtype=float).reshape(-1)
        T = float(self.unpack(theta)[1])
        # t in [0, T] up to rounding (t = T of another computation); beyond, an error, not a clamp
        hold = bool(hold)
        bad = t[~((t >= -1e-12 * T) & ((t <= T * (1 + 1e-12)) | (hold & (t < np.inf))))]
        if bad.size:
            where = "finite times >= 0" if hold else f"times in [0, T] = [0, {T:g}]"
            raise ValueError(f"t: expected {where}, got {bad[:3].tolist()}"
                             + (f" and {bad.size - 3} more" if bad.size > 3 else ""))
        s = np.clip(t / T, 0.0, 1.0)
        size = -(-max(len(s), 1) // 256) * 256
        s_pad = np.concatenate([s, np.full(size - len(s), s[-1] if len(s) else 0.0)])
        out = _sample_on(self, theta, jnp.asarray(_spline.basis_at(self.spline, s_pad)))
        out = {k: np.asarray(v)[: len(s)] for k, v in out.items()}
        out["t"] = t
        return out


@stored_jit()
def _sample_on(problem: MinEffortProblem, theta: Array, basis: Array) -> dict[str, Array]:
    q, qd, qdd = problem.trajectory(theta, basis)
    tau, (q_all, qd_all, qdd_all, status) = jax.vmap(problem.dynamics.torques_and_state)(q, qd, qdd)
    return dict(q=q, qd=qd, qdd=qdd, tau=tau, q_all=q_all, qd_all=qd_all, qdd_all=qdd_all,
                status=status)
