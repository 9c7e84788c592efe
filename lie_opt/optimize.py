"""Steepest descent, BFGS and modified Newton for :class:`~lie_opt.MinEffortProblem`
(paper Section V; THEORY.md section 8), each a ``lax.while_loop`` (jittable end to end), and
the same solve vmapped over a batch of start/goal pairs.

Every solve returns a :class:`Result` with a per-problem :class:`Status`, so that inside jit and
vmap one failed problem never spoils a batch; a single eager ``solve`` raises on failure unless
``throw=False``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .problem import MinEffortProblem

__all__ = ["Status", "Result", "solve", "solve_batch", "METHODS"]

METHODS = ("newton", "bfgs", "steepest_descent")


class Status(enum.IntEnum):
    """Why a solve stopped (an int32 in results; ``Status(int(r.status))`` names it)."""

    CONVERGED = 0
    MAX_ITERATIONS = 1
    LINE_SEARCH_FAILED = 2
    NON_FINITE = 3
    SINGULAR_CLOSURE = 4  # a closed chain's dependent-joint solve failed or hit a singularity
    RUNNING = -1


_MESSAGES = {
    Status.MAX_ITERATIONS: "reached max_iter before the gradient tolerance",
    Status.LINE_SEARCH_FAILED: "the line search found no decrease along the search direction",
    Status.NON_FINITE: "the cost or gradient became NaN or inf (bad start/goal or model numbers?)",
    Status.SINGULAR_CLOSURE: "a loop closure could not be solved (actuator singularity or "
    "unreachable configuration)",
}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Result:
    """Outcome of a solve; with :func:`solve_batch` every field has a leading batch axis.

    Attributes: params (P,), cost, grad_norm, status (int32, see :class:`Status`), iterations,
    history (dict of (max_iter + 1,) arrays: cost, grad_norm, step; NaN past the last
    iteration), problem (the problem solved, with batched boundary values for batches).
    """

    params: Array
    cost: Array
    grad_norm: Array
    status: Array
    iterations: Array
    history: dict
    problem: Any

    @property
    def converged(self) -> Array:
        return self.status == Status.CONVERGED

    def _member(self, i):
        if jnp.ndim(self.cost) == 0:
            return self
        return jax.tree_util.tree_map(lambda a: a[i], self)

    def duration(self, i: int | None = None) -> float:
        r = self._member(i)
        return float(r.problem.unpack(r.params)[1])

    def sample(self, t=None, num: int = 101, i: int | None = None) -> dict:
        """q, qd, qdd (spline coordinates), q_all... (all joints) and actuator torques on the
        physical time grid t (default: ``num`` points over [0, T]); ``i`` picks a batch member."""
        r = self._member(i)
        if t is None:
            t = np.linspace(0.0, r.duration(), num)
        return r.problem.sample(r.params, t)

    def torques(self, t=None, num: int = 101, i: int | None = None) -> Array:
        return self.sample(t, num, i)["tau"]

    def message(self) -> str:
        s = Status(int(self.status))
        return "converged" if s == Status.CONVERGED else _MESSAGES.get(s, s.name)


class SolveError(RuntimeError):
    """Raised by an eager :func:`solve` with ``throw=True`` when the solve did not converge."""


# ------------------------------------------------------------------------------ objectives
def _objective(problem: MinEffortProblem, derivatives: str):
    """J(theta) whose reverse-mode gradient is the analytic one (for optax's line search)."""

    @jax.custom_vjp
    def f(theta):
        return problem.cost(theta)

    def fwd(theta):
        J, g = problem.cost_and_grad(theta, derivatives)
        return J, g

    def bwd(g, ct):
        return (ct * g,)

    f.defvjp(fwd, bwd)
    return f


def _converged(J, gnorm, gtol, atol):
    return gnorm <= atol + gtol * jnp.abs(J)


def _backtrack(f, theta, J, slope, d, alpha0, max_steps, c1=1e-4, shrink=0.5):
    """Armijo backtracking: the largest alpha0 * shrink^k with f(theta + a d) <= J + c1 a slope."""

    def cond(c):
        k, a, Ja, ok = c
        return (~ok) & (k < max_steps)

    def body(c):
        k, a, _, _ = c
        a = jnp.where(k == 0, alpha0, a * shrink)
        Ja = f(theta + a * d)
        # Slack of a few ulps of J: near the optimum the predicted decrease c1 a slope falls
        # below the rounding of J itself, and an exact Armijo test would reject every step.
        slack = 8 * jnp.finfo(J.dtype).eps * jnp.abs(J)
        ok = jnp.isfinite(Ja) & (Ja <= J + c1 * a * slope + slack)
        return k + 1, a, Ja, ok

    k, a, Ja, ok = jax.lax.while_loop(cond, body, (0, alpha0, J, False))
    return a, Ja, ok


def _modified_newton_direction(H, g, eps):
    """d = -H_+^-1 g with H_+ = Q |Lambda|_eps Q^T: eigenvalues reflected and clipped below at
    eps * max|lambda| (always a descent direction, Newton's step where H is positive definite)."""
    lam, Q = jnp.linalg.eigh(H)
    floor = eps * jnp.maximum(jnp.max(jnp.abs(lam)), 1e-300)
    lam_mod = jnp.maximum(jnp.abs(lam), floor)
    return -(Q @ ((Q.T @ g) / lam_mod))


# ------------------------------------------------------------------------------ solvers
def _solve(problem, theta0, method, derivatives, hessian, max_iter, gtol, atol, max_ls, verbose):
    f = _objective(problem, derivatives)
    fg = lambda th: problem.cost_and_grad(th, derivatives)
    dtype = theta0.dtype
    nan = jnp.full(max_iter + 1, jnp.nan, dtype)

    J0, g0 = fg(theta0)
    P = theta0.shape[0]
    ls = optax.scale_by_zoom_linesearch(max_linesearch_steps=max_ls, initial_guess_strategy="one")

    def status_of(J, g):
        gn = jnp.linalg.norm(g)
        return jnp.where(
            ~(jnp.isfinite(J) & jnp.all(jnp.isfinite(g))),
            Status.NON_FINITE,
            jnp.where(_converged(J, gn, gtol, atol), Status.CONVERGED, Status.RUNNING),
        ).astype(jnp.int32)

    state0 = dict(
        theta=theta0, J=J0, g=g0, it=jnp.zeros((), jnp.int32), status=status_of(J0, g0),
        Hinv=jnp.eye(P, dtype=dtype), alpha=jnp.ones((), dtype),
        ls=ls.init(theta0),
        hist=dict(cost=nan.at[0].set(J0), grad_norm=nan.at[0].set(jnp.linalg.norm(g0)),
                  step=nan.at[0].set(0.0)),
    )

    def cond(s):
        return (s["status"] == Status.RUNNING) & (s["it"] < max_iter)

    def body(s):
        theta, J, g = s["theta"], s["J"], s["g"]
        if method == "newton":
            _, _, H = problem.cost_grad_hessian(theta, derivatives, hessian)
            d = _modified_newton_direction(H, g, 1e-10)
            a, _, ok = _backtrack(f, theta, J, g @ d, d, jnp.ones((), dtype), max_ls)
            step = a * d
            ls_state = s["ls"]
        elif method == "steepest_descent":
            d = -g
            a0 = jnp.minimum(2.0 * s["alpha"], 1e6)
            a, _, ok = _backtrack(f, theta, J, g @ d, d, a0, max_ls)
            step = a * d
            ls_state = s["ls"]
        else:  # BFGS, inverse-Hessian form, strong-Wolfe zoom line search (optax)
            d = -(s["Hinv"] @ g)
            d = jnp.where(g @ d < 0, d, -g)  # guard: never ascend
            step, ls_state = ls.update(d, s["ls"], theta, value=J, grad=g, value_fn=f)
            Jz = optax.tree_utils.tree_get(ls_state, "value")
            zoom_ok = jnp.isfinite(Jz) & (Jz < J)
            # Near the optimum the zoom search can miss its strong-Wolfe point within max_ls
            # steps; Armijo backtracking along the same direction (as Newton uses) takes over.
            a_bt, _, bt_ok = jax.lax.cond(
                zoom_ok,
                lambda: (jnp.zeros((), dtype), J, jnp.ones((), bool)),
                lambda: _backtrack(f, theta, J, g @ d, d, jnp.ones((), dtype), max_ls),
            )
            step = jnp.where(zoom_ok, step, a_bt * d)
            a = jnp.linalg.norm(step) / jnp.maximum(jnp.linalg.norm(d), 1e-300)
            ok = zoom_ok | bt_ok
        theta_new = jnp.where(ok, theta + step, theta)
        J_new, g_new = fg(theta_new)
        Hinv = s["Hinv"]
        if method == "bfgs":
            sv, y = theta_new - theta, g_new - g
            sy = sv @ y
            first = s["it"] == 0
            H0 = jnp.where(first, (sy / jnp.maximum(y @ y, 1e-300)) * jnp.eye(P, dtype=dtype), Hinv)
            rho = 1.0 / jnp.where(sy > 1e-12 * jnp.linalg.norm(sv) * jnp.linalg.norm(y), sy, jnp.inf)
            V = jnp.eye(P, dtype=dtype) - rho * jnp.outer(sv, y)
            Hinv = jnp.where(rho > 0, V @ H0 @ V.T + rho * jnp.outer(sv, sv), H0)
        it = s["it"] + 1
        status = jnp.where(ok, status_of(J_new, g_new), Status.LINE_SEARCH_FAILED).astype(jnp.int32)
        status = jnp.where((status == Status.RUNNING) & (it >= max_iter), Status.MAX_ITERATIONS, status)
        gnorm = jnp.linalg.norm(g_new)
        stepn = jnp.linalg.norm(theta_new - theta)
        if verbose:
            jax.debug.callback(_print_row, it, J_new, gnorm, stepn, ordered=True)
        hist = dict(cost=s["hist"]["cost"].at[it].set(J_new),
                    grad_norm=s["hist"]["grad_norm"].at[it].set(gnorm),
                    step=s["hist"]["step"].at[it].set(stepn))
        return dict(theta=theta_new, J=J_new, g=g_new, it=it, status=status.astype(jnp.int32),
                    Hinv=Hinv, alpha=jnp.where(ok, a, s["alpha"]), ls=ls_state, hist=hist)

    s = jax.lax.while_loop(cond, body, state0)
    status = jnp.where(s["status"] == Status.RUNNING, Status.MAX_ITERATIONS, s["status"])
    status = _closure_status(problem, s["theta"], status)
    return Result(s["theta"], s["J"], jnp.linalg.norm(s["g"]), status.astype(jnp.int32), s["it"],
                  s["hist"], problem)


def _closure_status(problem, theta, status):
    """Mark SINGULAR_CLOSURE where a closed chain's dependent-joint solve failed on a sample."""
    if not hasattr(problem.dynamics, "closure_status"):
        return status
    bad = jnp.any(problem.dynamics.closure_status(*problem.trajectory(theta)) != 0)
    return jnp.where(bad, Status.SINGULAR_CLOSURE, status)


_T0 = [0.0]


def _print_row(it, J, gnorm, step):
    print(f"{int(it):5d}  {float(J):14.8e}  {float(gnorm):11.4e}  {float(step):11.4e}  "
          f"{time.perf_counter() - _T0[0]:9.3f}s", flush=True)


def _check_args(method, max_iter):
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if int(max_iter) < 1:
        raise ValueError(f"max_iter: must be >= 1, got {max_iter}")


_jitted = jax.jit(_solve, static_argnames=("method", "derivatives", "hessian", "max_iter",
                                           "max_ls", "verbose"))


def solve(
    problem: MinEffortProblem,
    method: str = "newton",
    derivatives: str = "analytic",
    *,
    hessian: str = "exact",
    init: Array | None = None,
    max_iter: int = 200,
    gtol: float = 1e-8,
    atol: float = 0.0,
    max_linesearch_steps: int = 40,
    verbose: bool = False,
    throw: bool = True,
    matmul_precision: str | None = "float32",
) -> Result:
    """Minimize the problem's cost from ``init`` (default: the straight-line guess).

    Stops when |grad J| <= atol + gtol |J| (``Status.CONVERGED``), after ``max_iter`` iterations,
    on a failed line search or a non-finite cost. Jittable (``throw`` is ignored under a trace).
    ``verbose`` prints iteration, cost, gradient norm, step and elapsed time as it runs.

    matmul_precision: ``jax.default_matmul_precision`` while the solver is traced (float32 only;
    float64 is unaffected). The default "float32" keeps true float32 products: JAX's own default
    lets GPUs use TF32 (10-bit mantissas), which makes Newton steps and line searches fail (see
    the README). None inherits the caller's setting (needed under an outer jit, where the outer
    trace's setting applies).
    """
    _check_args(method, max_iter)
    theta0 = problem.initial_guess() if init is None else jnp.asarray(init)
    if theta0.shape != (problem.num_params,):
        raise ValueError(f"init: expected shape ({problem.num_params},), got {theta0.shape}")
    if verbose:
        _T0[0] = time.perf_counter()
        print(f"{'iter':>5}  {'cost':>14}  {'|grad|':>11}  {'step':>11}  {'elapsed':>10}", flush=True)
    with _precision(matmul_precision):
        res = _jitted(problem, theta0, method, derivatives, hessian, int(max_iter), gtol, atol,
                      int(max_linesearch_steps), bool(verbose))
    if throw and not isinstance(res.status, jax.core.Tracer) and int(res.status) != Status.CONVERGED:
        raise SolveError(
            f"solve({method!r}) stopped after {int(res.iterations)} iterations: {res.message()} "
            f"(cost {float(res.cost):.6g}, |grad| {float(res.grad_norm):.3g}); "
            "pass throw=False to get the Result anyway"
        )
    return res


def solve_batch(
    problem: MinEffortProblem,
    starts: Array,
    goals: Array,
    durations: Array | None = None,
    method: str = "newton",
    derivatives: str = "analytic",
    *,
    hessian: str = "exact",
    max_iter: int = 200,
    gtol: float = 1e-8,
    atol: float = 0.0,
    max_linesearch_steps: int = 40,
    devices: None | str | Mesh = None,
    matmul_precision: str | None = "float32",
) -> Result:
    """Solve one problem per (start, goal[, duration]) in one vmapped call; no Python loop.

    starts, goals: (B, n) or (B, 3, n); durations: (B,) or None (the problem's). Each member has
    its own status and iteration count; members with bad data (NaN) end with
    ``Status.NON_FINITE`` and leave the others untouched.

    devices: None (the default device), "all" (every local device) or a 1-d
    ``jax.sharding.Mesh``: the batch axis is split across the mesh with ``jax.shard_map``, each
    device running its own while-loops (no per-iteration synchronisation). The batch is padded
    to a multiple of the device count with copies of member 0, which are dropped again, so the
    result is in the caller's order and equals the unsharded one.

    matmul_precision: as in :func:`solve`.
    """
    _check_args(method, max_iter)
    starts, goals = jnp.asarray(starts, float), jnp.asarray(goals, float)
    B = starts.shape[0]
    if goals.shape[0] != B:
        raise ValueError(f"goals: expected {B} rows to match starts, got {goals.shape[0]}")
    if durations is None:
        durations = jnp.full(B, problem.duration)
    durations = jnp.asarray(durations, float)
    if durations.shape != (B,):
        raise ValueError(f"durations: expected shape ({B},), got {durations.shape}")
    args = (method, derivatives, hessian, int(max_iter), gtol, atol, int(max_linesearch_steps))
    if devices is None:
        with _precision(matmul_precision):
            return _batched(problem, starts, goals, durations, *args)

    mesh = _mesh(devices)
    k = mesh.devices.size
    pad = (-B) % k
    padded = [jnp.concatenate([a, jnp.repeat(a[:1], pad, 0)]) for a in (starts, goals, durations)]
    with _precision(matmul_precision):
        res = _sharded(problem, *padded, mesh, *args)
    return jax.tree_util.tree_map(lambda a: a[:B], _with_problem(res, problem, starts, goals, durations))


MATMUL_PRECISIONS = ("float32", "tensorfloat32", "bfloat16", "highest", "high", "default")


def _precision(value: str | None):
    """The context of ``matmul_precision`` (see :func:`solve`)."""
    if value is None:
        return contextlib.nullcontext()
    if value not in MATMUL_PRECISIONS:
        raise ValueError(f"matmul_precision: expected None or one of {MATMUL_PRECISIONS}, got {value!r}")
    return jax.default_matmul_precision(value)


def _mesh(devices) -> Mesh:
    if isinstance(devices, Mesh):
        if devices.devices.ndim != 1:
            raise ValueError(f"devices: expected a 1-d Mesh, got axes {devices.axis_names}")
        return devices
    if devices == "all":
        return Mesh(np.array(jax.devices()), ("batch",))
    raise ValueError(f"devices: expected None, 'all' or a jax.sharding.Mesh, got {devices!r}")


def _with_problem(res: Result, problem, starts, goals, durations) -> Result:
    """Attach the batched problem (boundary values per member) to a sharded result."""
    batched = jax.vmap(lambda s, g, T: problem.with_boundary(s, g, T))(starts, goals, durations)
    pad = res.cost.shape[0] - starts.shape[0]
    batched = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[:1], pad, 0)]), batched)
    return dataclasses.replace(res, problem=batched)


@functools.partial(
    jax.jit, static_argnames=("mesh", "method", "derivatives", "hessian", "max_iter", "max_ls")
)
def _sharded(problem, starts, goals, durations, mesh, method, derivatives, hessian, max_iter, gtol,
             atol, max_ls):
    spec = PartitionSpec(mesh.axis_names[0])

    def local(p, s, g, T, gtol, atol):
        r = _batched_impl(p, s, g, T, method, derivatives, hessian, max_iter, gtol, atol, max_ls)
        return dataclasses.replace(r, problem=None)

    f = jax.shard_map(local, mesh=mesh, in_specs=(PartitionSpec(), spec, spec, spec,
                                                  PartitionSpec(), PartitionSpec()),
                      out_specs=spec, check_vma=False)
    return f(problem, starts, goals, durations, gtol, atol)


def _batched_impl(problem, starts, goals, durations, method, derivatives, hessian, max_iter, gtol, atol,
             max_ls):
    def one(s, g, T):
        p = problem.with_boundary(s, g, T)
        return _solve(p, p.initial_guess(), method, derivatives, hessian, max_iter, gtol, atol,
                      max_ls, False)

    return jax.vmap(one)(starts, goals, durations)


_batched = functools.partial(
    jax.jit, static_argnames=("method", "derivatives", "hessian", "max_iter", "max_ls")
)(_batched_impl)
