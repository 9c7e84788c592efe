"""Steepest descent, BFGS and modified Newton for :class:`~lie_opt.MinEffortProblem`
(docs/optimization.md §3-§5; paper Section V), each a ``lax.while_loop`` (jittable end to end),
and the same solve over a batch of start/goal pairs (vmapped, or run by a pool of solver slots).

Every solve returns a :class:`Result` with a per-problem :class:`Status`, so that inside jit and
vmap one failed problem never spoils a batch; a single eager ``solve`` raises on failure unless
``throw=False``.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .cache import stored_jit
from .interface import check_derivatives
from .platforms import default_platform
from .checks import as_int, check_count, check_nonnegative
from .problem import HESSIANS, MinEffortProblem
from .pytree import pytree_dataclass, replace
from .status import Status

__all__ = ["Result", "History", "SolveError", "solve", "solve_batch", "solve_multistart",
           "multistart_guesses", "METHODS"]

METHODS = ("newton", "bfgs", "steepest_descent")


class History(NamedTuple):
    """Per-iteration records, each (max_iter + 1,): entry k after iteration k (0: the initial
    guess), NaN past the last iteration."""

    cost: Array
    grad_norm: Array
    step: Array  # |theta_k - theta_{k-1}|


@pytree_dataclass
class Result:
    """Outcome of a solve; with :func:`solve_batch` every field has a leading batch axis (B,).

    Attributes:
      params: (P,) the final parameters theta.
      cost: () J(theta); NaN for ``Status.INVALID_INPUT``.
      grad_norm: () |grad J(theta)|.
      status: () int32 :class:`Status`.
      iterations: () int32 iterations taken.
      history: :class:`History`.
      problem: the problem solved (with batched boundary values for batches).
    """

    params: Array
    cost: Array
    grad_norm: Array
    status: Array
    iterations: Array
    history: History
    problem: MinEffortProblem

    @property
    def converged(self) -> Array:
        return self.status == Status.CONVERGED

    @property
    def is_batch(self) -> bool:
        return jnp.ndim(self.cost) > 0

    def member(self, i: int | None = None) -> "Result":
        """Batch member ``i``; a single result is returned as is (``i`` must then be None)."""
        if not self.is_batch:
            if i is not None:
                raise ValueError("i: this result is not a batch")
            return self
        B = self.cost.shape[0]
        if i is None:
            raise ValueError(f"i: this result is a batch of {B}; pass i to pick a member")
        k = as_int(i)
        if k is None or not -B <= k < B:
            raise ValueError(f"i: expected a member index in [-{B}, {B}), got {i!r}")
        return jax.tree_util.tree_map(lambda a: a[k], self)

    def duration(self, i: int | None = None) -> float:
        """The motion's duration T (member ``i`` of a batch)."""
        r = self.member(i)
        return float(r.problem.unpack(r.params)[1])

    def sample(self, t=None, num: int = 101, i: int | None = None) -> dict:
        """:meth:`MinEffortProblem.sample` of the solution on times t (default: ``num`` points
        over [0, T]); ``i`` picks a batch member."""
        r = self.member(i)
        if t is None:
            t = np.linspace(0.0, r.duration(), num)
        return r.problem.sample(r.params, t)

    def torques(self, t=None, num: int = 101, i: int | None = None) -> np.ndarray:
        """Actuator torques (M, m) on the times of :meth:`sample`."""
        return self.sample(t, num, i)["tau"]

    def message(self) -> str:
        """What the status means (a single result)."""
        return Status(int(self.member().status)).message


def _comparison_params(result: "Result", initial) -> Array | None:
    """theta of the comparison motion: the problem's straight-line guess, given params, or None."""
    if initial is None or initial is False:
        return None
    if initial is True:
        return result.problem.initial_guess()
    theta = jnp.asarray(initial)
    if theta.shape != result.params.shape:
        raise ValueError(
            f"initial: expected params of shape {result.params.shape}, got {theta.shape}"
        )
    return theta


class SolveError(RuntimeError):
    """Raised by an eager :func:`solve` with ``throw=True`` when the solve did not converge."""


class SolverState(NamedTuple):
    """The loop state of every method.

    Attributes:
      theta: (P,) the next point to evaluate (the last one evaluated once the loop stops).
      cost: () J at the last point evaluated.
      grad: (P,) grad J there.
      prev_theta: (P,) the point evaluated before ``theta`` (BFGS's secant pair).
      iteration: () int32 steps taken.
      status: () int32 :class:`Status` (``RUNNING`` while iterating).
      inv_hessian: (P, P) BFGS's inverse-Hessian approximation (unused by the others).
      step_size: () the last accepted step length (steepest descent starts from twice it).
      linesearch: optax's zoom line-search state (BFGS; None for the others).
      history: :class:`History`.
    """

    theta: Array
    cost: Array
    grad: Array
    prev_theta: Array
    iteration: Array
    status: Array
    inv_hessian: Array
    step_size: Array
    linesearch: Any
    history: History


class Point(NamedTuple):
    """An evaluated point: theta (P,), J, grad J (P,) and, for Newton, the Hessian (P, P)."""

    theta: Array
    cost: Array
    grad: Array
    hessian: Array | None


class _Context(NamedTuple):
    """What a method's step needs besides the state."""

    problem: MinEffortProblem
    f: Callable[[Array], Array]  # J(theta), reverse-mode gradient the analytic one
    derivatives: str
    hessian: str
    max_ls: int
    linesearch: Any  # optax.GradientTransformationExtraArgs (BFGS), else None


# ------------------------------------------------------------------------------ objectives
def _objective(problem: MinEffortProblem, derivatives: str) -> Callable[[Array], Array]:
    """J(theta) whose reverse-mode gradient is the analytic one (for optax's line search)."""

    @jax.custom_vjp
    def f(theta):
        return problem.cost(theta)

    def fwd(theta):
        return problem.cost_and_grad(theta, derivatives)

    def bwd(g, ct):
        # A zero cotangent gives a zero gradient even where g is not finite (a stopped batch
        # member's stand-in line search, see _bfgs_step, selects away from f).
        return (jnp.where(ct == 0, jnp.zeros_like(g), ct * g),)

    f.defvjp(fwd, bwd)
    return f


def _converged(J, gnorm, gtol, atol):
    return gnorm <= atol + gtol * jnp.abs(J)


def backtrack(f, theta, J, slope, d, alpha0, max_steps, c1=1e-4, shrink=0.5, active=True):
    """Armijo backtracking: the largest alpha0 * shrink^k (k < max_steps) with
    f(theta + a d) <= J + c1 a slope (+ a few ulps of J); returns (a, f(theta + a d), ok).

    ``active`` False takes no trial and returns (alpha0, J, True): under vmap a member that has
    stopped (converged, or a NaN start whose every trial would fail) must not keep the batch's
    loop running for max_steps trials."""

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

    k, a, Ja, ok = jax.lax.while_loop(cond, body, (0, alpha0, J, ~jnp.asarray(active)))
    return a, Ja, ok


def modified_newton_direction(H: Array, g: Array, eps: float) -> Array:
    """d = -H_+^-1 g with H_+ = Q |Lambda|_eps Q^T: eigenvalues reflected and clipped below at
    eps * max|lambda| (always a descent direction; Newton's step where H is positive definite)."""
    lam, Q = jnp.linalg.eigh(H)
    floor = eps * jnp.maximum(jnp.max(jnp.abs(lam), initial=0.0), 1e-300)  # initial: no parameters
    lam_mod = jnp.maximum(jnp.abs(lam), floor)
    return -(Q @ ((Q.T @ g) / lam_mod))


def bfgs_update(Hinv: Array, s: Array, y: Array, first: Array) -> Array:
    """The BFGS inverse-Hessian update (Hinv_new y = s, the secant condition); the first update
    starts from (s.y / y.y) I when s.y > 0; skipped unless s.y > 0 (curvature condition)."""
    eye = jnp.eye(s.shape[0], dtype=s.dtype)
    sy = s @ y
    H0 = jnp.where(first & (sy > 0), (sy / jnp.maximum(y @ y, 1e-300)) * eye, Hinv)
    rho = 1.0 / jnp.where(sy > 1e-12 * jnp.linalg.norm(s) * jnp.linalg.norm(y), sy, jnp.inf)
    V = eye - rho * jnp.outer(s, y)
    return jnp.where(rho > 0, V @ H0 @ V.T + rho * jnp.outer(s, s), H0)


# ------------------------------------------------------------------------------ the methods
# Each returns (step, step length, accepted, line-search state) at the evaluated point x;
# ``running`` is False for a problem that has stopped (its step is discarded).
def _newton_step(ctx: _Context, x: Point, s: SolverState, running: Array):
    d = modified_newton_direction(x.hessian, x.grad, 1e-10)
    a, _, ok = backtrack(ctx.f, x.theta, x.cost, x.grad @ d, d, jnp.ones_like(x.cost), ctx.max_ls,
                         active=running)
    return a * d, a, ok, s.linesearch


def _steepest_descent_step(ctx: _Context, x: Point, s: SolverState, running: Array):
    d = -x.grad
    a0 = jnp.minimum(2.0 * s.step_size, 1e6)
    a, _, ok = backtrack(ctx.f, x.theta, x.cost, x.grad @ d, d, a0, ctx.max_ls, active=running)
    return a * d, a, ok, s.linesearch


def _bfgs_step(ctx: _Context, x: Point, s: SolverState, running: Array):
    """Strong-Wolfe zoom line search (optax) along -Hinv g; Armijo backtracking along the same
    direction where the zoom finds no decrease (it can miss within max_ls steps near the optimum)."""
    import optax

    theta, J, g = x.theta, x.cost, x.grad
    d = -(s.inv_hessian @ g)
    d = jnp.where(g @ d < 0, d, -g)  # guard: never ascend
    # A stopped member (under vmap) searches a stand-in instead, t -> |t - e|^2 / 2 from t = 0
    # along e, whose first trial meets the strong Wolfe conditions: it ends optax's zoom loop at
    # once instead of running it for max_linesearch_steps (its step is discarded).
    e = (jnp.arange(theta.shape[0]) == 0).astype(theta.dtype)  # e_0 (empty without parameters)
    value_fn = lambda t: jnp.where(running, ctx.f(t), 0.5 * jnp.sum((t - e) ** 2))
    pick = lambda real, stand_in: jnp.where(running, real, stand_in)
    step, ls_state = ctx.linesearch.update(
        pick(d, e), s.linesearch, pick(theta, 0.0), value=pick(J, 0.5), grad=pick(g, -e),
        value_fn=value_fn,
    )
    Jz = optax.tree_utils.tree_get(ls_state, "value")
    zoom_ok = jnp.isfinite(Jz) & (Jz < J)
    a_bt, _, bt_ok = jax.lax.cond(
        zoom_ok,
        lambda: (jnp.zeros_like(J), J, jnp.ones((), bool)),
        lambda: backtrack(ctx.f, theta, J, g @ d, d, jnp.ones_like(J), ctx.max_ls, active=running),
    )
    step = jnp.where(zoom_ok, step, a_bt * d)
    a = jnp.linalg.norm(step) / jnp.maximum(jnp.linalg.norm(d), 1e-300)
    return step, a, zoom_ok | bt_ok, ls_state


_STEPS = {"newton": _newton_step, "bfgs": _bfgs_step, "steepest_descent": _steepest_descent_step}


def _valid_input(problem: MinEffortProblem) -> Array:
    """False where the (possibly traced) duration is not positive and finite."""
    T = problem.duration
    return jnp.isfinite(T) & (T > 0)


class _Final(NamedTuple):
    """What a stopped solve's outputs are formed from (the fields of :class:`SolverState`)."""

    theta: Array
    cost: Array
    grad: Array
    status: Array
    iteration: Array
    history: History

    @classmethod
    def of(cls, s: SolverState) -> "_Final":
        return cls(s.theta, s.cost, s.grad, s.status, s.iteration, s.history)


class _Method(NamedTuple):
    """One method's solve split into its parts: ``start(problem, theta0)`` -> the loop state,
    ``advance(problem, state)`` -> the state after one pass of the loop, ``finish(problem,
    _Final.of(state))`` -> the outputs of a stopped state. ``_iterate`` runs them as one while-loop; a pool of solver slots
    (:func:`_pooled`) runs ``advance`` on several problems at once."""

    start: Callable
    advance: Callable
    finish: Callable


def _method(method, derivatives, hessian, max_iter, max_ls, gtol, atol) -> _Method:
    """The parts of one solve (see :class:`_Method`). Each pass of the loop evaluates the current
    point once (J and grad J, with the Hessian for Newton), tests convergence there, and takes
    the method's step; so the program holds one copy of each evaluation."""
    zoom = None  # optax's zoom line search, BFGS's only (optax is imported on first trace)
    if method == "bfgs":
        import optax

        zoom = optax.scale_by_zoom_linesearch(max_linesearch_steps=max_ls, initial_guess_strategy="one")

    def start(problem, theta0):
        dtype = theta0.dtype
        nan = jnp.full(max_iter + 1, jnp.nan, dtype)
        return SolverState(
            theta=theta0, cost=jnp.full((), jnp.nan, dtype), grad=jnp.full_like(theta0, jnp.nan),
            prev_theta=theta0, iteration=jnp.zeros((), jnp.int32),
            status=jnp.where(_valid_input(problem), Status.RUNNING, Status.INVALID_INPUT).astype(jnp.int32),
            inv_hessian=jnp.eye(theta0.shape[0], dtype=dtype), step_size=jnp.ones((), dtype),
            linesearch=None if zoom is None else zoom.init(theta0),
            history=History(nan, nan, nan.at[0].set(0.0)),
        )

    def advance(problem, s: SolverState) -> SolverState:
        ctx = _Context(problem, _objective(problem, derivatives), derivatives, hessian, max_ls, zoom)
        if method == "newton":
            x = Point(s.theta, *problem.cost_grad_hessian(s.theta, derivatives, hessian))
        else:
            x = Point(s.theta, *problem.cost_and_grad(s.theta, derivatives), None)
        k = s.iteration
        gnorm = jnp.linalg.norm(x.grad)
        finite = jnp.isfinite(x.cost) & jnp.all(jnp.isfinite(x.grad))
        status = jnp.where(_converged(x.cost, gnorm, gtol, atol), Status.CONVERGED, Status.RUNNING)
        status = jnp.where(finite, status, Status.NON_FINITE)
        status = jnp.where((status == Status.RUNNING) & (k >= max_iter), Status.MAX_ITERATIONS, status)
        # A state that had stopped stays stopped (under vmap the loop body runs for it too): no
        # line-search trials, and its outputs are discarded by the caller.
        status = jnp.where(s.status == Status.RUNNING, status, s.status)
        Hinv = s.inv_hessian
        if method == "bfgs":
            Hinv = jnp.where(k > 0, bfgs_update(Hinv, x.theta - s.prev_theta, x.grad - s.grad, k == 1), Hinv)
        s = s._replace(inv_hessian=Hinv)
        running = status == Status.RUNNING
        step, a, ok, ls_state = jax.lax.cond(
            running,
            lambda: _STEPS[method](ctx, x, s, running),
            lambda: (jnp.zeros_like(x.theta), jnp.zeros_like(x.cost), jnp.ones((), bool), s.linesearch),
        )
        status = jnp.where((status == Status.RUNNING) & ~ok, Status.LINE_SEARCH_FAILED, status)
        move = status == Status.RUNNING
        # Entries k (and k + 1) as selects, not scatters: under vmap k differs per member, and
        # XLA's CPU backend runs a batched scatter as a loop over the members.
        h, slot = s.history, jnp.arange(max_iter + 1)
        history = History(
            jnp.where(slot == k, x.cost, h.cost), jnp.where(slot == k, gnorm, h.grad_norm),
            jnp.where(move & (slot == k + 1), jnp.linalg.norm(step), h.step),
        )
        return SolverState(
            theta=jnp.where(move, x.theta + step, x.theta), cost=x.cost, grad=x.grad,
            prev_theta=x.theta, iteration=k + move.astype(jnp.int32), status=status.astype(jnp.int32),
            inv_hessian=Hinv, step_size=jnp.where(move, a, s.step_size), linesearch=ls_state,
            history=history,
        )

    def finish(problem, s: _Final):
        closure = problem.dynamics.closure_status(*problem.trajectory(s.theta))
        status = jnp.where((s.status != Status.INVALID_INPUT) & (closure != Status.CONVERGED), closure, s.status)
        cost = jnp.where(status == Status.INVALID_INPUT, jnp.nan, s.cost)
        return s.theta, cost, jnp.linalg.norm(s.grad), status.astype(jnp.int32), s.iteration, s.history

    return _Method(start, advance, finish)


def _iterate(problem, theta0, gtol, atol, method, derivatives, hessian, max_iter, max_ls):
    """One solve as one while-loop (the parts of :func:`_method`)."""
    m = _method(method, derivatives, hessian, max_iter, max_ls, gtol, atol)
    s = jax.lax.while_loop(lambda s: s.status == Status.RUNNING, lambda s: m.advance(problem, s),
                           m.start(problem, theta0))
    return m.finish(problem, _Final.of(s))


@functools.partial(jax.custom_jvp, nondiff_argnums=(4, 5, 6, 7, 8))
def _optimum(problem, theta0, gtol, atol, method, derivatives, hessian, max_iter, max_ls):
    """The solve, differentiable in the problem by the implicit function theorem."""
    return _iterate(problem, theta0, gtol, atol, method, derivatives, hessian, max_iter, max_ls)


@_optimum.defjvp
def _optimum_jvp(method, derivatives, hessian, max_iter, max_ls, primals, tangents):
    """At a converged optimum grad J(theta*, p) = 0, so dtheta* = -H^-1 d(grad J)/dp . dp with the
    exact Hessian H, and dJ* = dJ/dp . dp + grad J . dtheta* (docs/optimization.md §6). The
    initial guess and tolerances have no derivative; members that did not converge get NaN."""
    problem, theta0, gtol, atol = primals
    out = _optimum(problem, theta0, gtol, atol, method, derivatives, hessian, max_iter, max_ls)
    dtheta, dcost = _tangents_at_optimum(lambda p: p, (problem,), (tangents[0],), out[0], out[3],
                                         derivatives)
    return out, _output_tangents(out, dtheta, dcost)


def _tangents_at_optimum(member, primals, tangents, theta, status, derivatives):
    """(dtheta*, dJ*) of the problem ``member(*primals)`` at its optimum theta, for the tangents
    of ``primals`` (see :func:`_optimum_jvp`); NaN unless ``status`` is CONVERGED."""
    _, _, H = member(*primals).cost_grad_hessian(theta, derivatives, "exact")
    grad = lambda *a: member(*a).cost_and_grad(theta, derivatives)[1]
    _, dgrad = jax.jvp(grad, primals, tangents)
    dtheta = -jnp.linalg.solve(H, dgrad)
    _, dcost = jax.jvp(lambda a, th: member(*a).cost(th), (primals, theta), (tangents, dtheta))
    # NaN by a product, not a select: a select's transpose would give the failed member a zero
    # cotangent, and jax.grad a silent 0 instead of NaN.
    scale = jnp.where(status == Status.CONVERGED, 1.0, jnp.nan).astype(dtheta.dtype)
    return dtheta * scale, dcost * scale


def _output_tangents(out, dtheta, dcost):
    """Tangents of a solve's outputs (theta, cost, grad_norm, status, iterations, history):
    only theta and the cost have one."""
    float0 = lambda a: np.zeros(np.shape(a), jax.dtypes.float0)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, (out[2], out[5]))
    return (dtheta, dcost, zeros[0], float0(out[3]), float0(out[4]), zeros[1])


def _select(mask: Array, new, old):
    """``new`` where the (B,) ``mask`` holds, else ``old``, for every (B, ...) leaf."""
    pick = lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b)
    return jax.tree_util.tree_map(pick, new, old)


@functools.partial(jax.custom_jvp, nondiff_argnums=(6, 7, 8, 9, 10, 11))
def _pooled(problem, starts, goals, durations, gtol, atol, slots, method, derivatives, hessian,
            max_iter, max_ls):
    """The batch's solves run by a pool of ``slots`` solver slots: each pass of one while-loop
    advances every slot by one iteration of its own problem; a slot whose problem stopped hands
    its state to the outputs and takes the next unstarted problem. A member holds a slot
    for its iterations plus one pass (the last finds it converged), so the work is about
    B (i_mean + 1) / W + i_max passes of W slots, not i_max passes of B; each member's iterates
    are those of its own solve. Returns the outputs of :func:`_iterate`, each with the leading
    axis B."""
    m = _method(method, derivatives, hessian, max_iter, max_ls, gtol, atol)
    B = starts.shape[0]
    member = lambda i: problem.with_boundary(starts[i], goals[i], durations[i])

    def fresh(i):  # the start of member i; past the last member, an empty slot (not running)
        p = member(jnp.minimum(i, B - 1))
        s = m.start(p, p.initial_guess())
        return s._replace(status=jnp.where(i < B, s.status, Status.INVALID_INPUT).astype(jnp.int32))

    def advance(i, s):
        return _select(s.status == Status.RUNNING, m.advance(member(jnp.minimum(i, B - 1)), s), s)

    def body(c):
        idx, slot, out, queued = c
        slot = jax.vmap(advance)(idx, slot)
        done = (slot.status != Status.RUNNING) & (idx < B)
        out = jax.tree_util.tree_map(lambda o, v: o.at[jnp.where(done, idx, B)].set(v, mode="drop"),
                                     out, _Final.of(slot))
        idx = jnp.where(done, queued + jnp.cumsum(done) - 1, idx)
        idx = jnp.where(done & (idx >= B), B, idx)
        slot = _select(done, jax.vmap(fresh)(idx), slot)
        return idx, slot, out, queued + jnp.sum(done)

    idx = jnp.arange(slots)
    slot = jax.vmap(fresh)(idx)
    out = jax.tree_util.tree_map(lambda a: jnp.zeros((B,) + a.shape[1:], a.dtype), _Final.of(slot))
    _, _, out, _ = jax.lax.while_loop(lambda c: jnp.any(c[0] < B), body, (idx, slot, out, slots))
    return jax.vmap(lambda i, s: m.finish(member(i), s))(jnp.arange(B), out)


@_pooled.defjvp
def _pooled_jvp(slots, method, derivatives, hessian, max_iter, max_ls, primals, tangents):
    """Each member's tangents at its optimum (:func:`_optimum_jvp`), through its boundary values
    and the shared problem."""
    problem, starts, goals, durations = primals[:4]
    out = _pooled(*primals, slots, method, derivatives, hessian, max_iter, max_ls)
    member = lambda p, s, g, T: p.with_boundary(s, g, T)
    dproblem = tangents[0]

    def one(theta, status, s, g, T, ds, dg, dT):
        return _tangents_at_optimum(member, (problem, s, g, T), (dproblem, ds, dg, dT), theta,
                                    status, derivatives)

    dtheta, dcost = jax.vmap(one)(out[0], out[3], starts, goals, durations, *tangents[1:4])
    return out, _output_tangents(out, dtheta, dcost)


def _solve(problem, theta0, method, derivatives, hessian, max_iter, gtol, atol, max_ls):
    theta, cost, grad_norm, status, iterations, history = _optimum(
        problem, theta0, gtol, atol, method, derivatives, hessian, max_iter, max_ls
    )
    return Result(theta, cost, grad_norm, status, iterations, history, problem)


@stored_jit(static_argnames=("method", "derivatives", "hessian", "max_iter", "max_ls"))
def _solve_arrays(problem, theta0, gtol, atol, *, method, derivatives, hessian, max_iter, max_ls):
    """One solve as a tuple of arrays (params, cost, grad_norm, status, iterations, history
    fields): the program :func:`solve` runs, kept in the program store when it is on."""
    out = _optimum(problem, theta0, gtol, atol, method, derivatives, hessian, max_iter, max_ls)
    return (*out[:5], tuple(out[5]))


def print_history(result: Result) -> None:
    """The per-iteration table of a single result: iteration, cost, |grad J|, step."""
    k = int(result.iterations)
    h = jax.tree_util.tree_map(np.asarray, result.history)
    print(f"{'iter':>5}  {'cost':>16}  {'|grad|':>11}  {'step':>11}")
    for i in range(k + 1):
        print(f"{i:5d}  {h.cost[i]:16.10e}  {h.grad_norm[i]:11.4e}  {h.step[i]:11.4e}")


# solve_batch's pool on a CPU (slots="auto"): 16 slots, the fastest width of 4-64 measured
# there, for a device's share of the batch from 64 members (benchmarks/results/pool_cpu/).
CPU_SLOTS = 16
CPU_POOL_FROM = 64


def _check_slots(slots) -> int | str | None:
    """``slots`` as "auto", None or an int >= 1; anything else raises naming it."""
    if slots is None or (isinstance(slots, str) and slots == "auto"):
        return slots
    if isinstance(slots, bool) or not isinstance(slots, (int, np.integer)) or slots < 1:
        raise ValueError(f"slots: expected 'auto', None or an int >= 1, got {slots!r}")
    return int(slots)


def _resolved_slots(slots: int | str | None, platform: str, per_device: int) -> int | None:
    """``slots="auto"``: :data:`CPU_SLOTS` on a CPU where a device's share of the batch is at
    least :data:`CPU_POOL_FROM`, else None (the vmapped batch); other values as they are."""
    if slots != "auto":
        return slots
    return CPU_SLOTS if platform == "cpu" and per_device >= CPU_POOL_FROM else None


def _check_args(method, derivatives, hessian, max_iter, gtol, atol, max_ls) -> tuple[int, int]:
    """Every solve's options checked, each error naming its argument; (max_iter, max_ls) as ints."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    check_derivatives(derivatives)
    if hessian not in HESSIANS:
        raise ValueError(f"hessian: expected one of {HESSIANS}, got {hessian!r}")
    check_nonnegative("gtol", gtol)
    check_nonnegative("atol", atol)
    return check_count("max_iter", max_iter), check_count("max_linesearch_steps", max_ls)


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
    """Minimize the problem's cost from ``init`` (P,) (default: the straight-line guess).

    Stops when |grad J| <= atol + gtol |J| (``Status.CONVERGED``), after ``max_iter`` iterations,
    on a failed line search or a non-finite cost; where the optimal cost is zero, only
    ``atol`` > 0 can stop it. Jittable (``throw`` and ``verbose`` are
    ignored under a trace). ``verbose`` prints the iteration table (iteration 0 first) and the
    wall time once the solve returns; it compiles the same program as a silent solve.

    matmul_precision: ``jax.default_matmul_precision`` while the solver is traced (float32 only;
    float64 is unaffected). The default "float32" keeps true float32 products: JAX's own default
    lets GPUs use TF32 (10-bit mantissas), which makes Newton steps and line searches fail. None
    inherits the caller's setting (needed under an outer jit, where the outer trace's setting
    applies).
    """
    args, static = _solve_inputs(problem, method, derivatives, hessian, init, max_iter, gtol, atol,
                                 max_linesearch_steps)
    t0 = time.perf_counter()
    with _precision(matmul_precision):
        res = _as_result(problem, _solve_arrays(*args, **static))
    if isinstance(res.status, jax.core.Tracer):
        return res
    if verbose:
        print_history(res)
        print(f"{Status(int(res.status)).name} after {int(res.iterations)} iterations, "
              f"{time.perf_counter() - t0:.3f} s (compilation included)", flush=True)
    if throw and int(res.status) != Status.CONVERGED:
        raise SolveError(
            f"solve({method!r}) stopped after {int(res.iterations)} iterations: {res.message()} "
            f"(cost {float(res.cost):.6g}, |grad| {float(res.grad_norm):.3g}); "
            "pass throw=False to get the Result anyway"
        )
    return res


def _solve_inputs(problem, method, derivatives, hessian, init, max_iter, gtol, atol, max_ls):
    """The checked arguments of the solve program: (positional, static keywords)."""
    max_iter, max_ls = _check_args(method, derivatives, hessian, max_iter, gtol, atol, max_ls)
    theta0 = problem.initial_guess()
    if init is not None:
        try:
            a = init if isinstance(init, jax.core.Tracer) else np.asarray(init)  # lists too
        except ValueError:  # ragged
            a = np.asarray(None)
        if not (jnp.issubdtype(a.dtype, jnp.integer) or jnp.issubdtype(a.dtype, jnp.floating)):
            raise ValueError(f"init: expected real numbers, got {init!r:.80}")
        theta0 = jnp.asarray(a, theta0.dtype)  # the problem's dtype (an int or float32 guess too)
    if theta0.shape != (problem.num_params,):
        raise ValueError(f"init: expected shape ({problem.num_params},), got {theta0.shape}")
    return (problem, theta0, gtol, atol), dict(method=method, derivatives=derivatives, hessian=hessian,
                                               max_iter=max_iter, max_ls=max_ls)


def _as_result(problem: MinEffortProblem, out: tuple) -> Result:
    *fields, history = out
    return Result(*fields, History(*history), problem)


def compiled_solve(problem: MinEffortProblem, *args: Any, **kwargs: Any) -> Callable[[], Result]:
    """The program of ``solve(problem, *args, **kwargs)``, compiled (or loaded from the cache)
    now and returned as a function of no arguments that runs it and returns the :class:`Result`,
    so that a caller (the command line) can time compilation and the solve apart; ``verbose``
    and ``throw`` do not apply. With the program store on
    (:func:`~lie_opt.enable_compilation_cache`), later ``solve`` calls with arguments of the
    same structure run the same executable. Call outside jit; bad arguments raise as in solve."""
    bound = inspect.signature(solve).bind(problem, *args, **kwargs)
    bound.apply_defaults()
    a = bound.arguments
    args, static = _solve_inputs(problem, a["method"], a["derivatives"], a["hessian"], a["init"],
                                 a["max_iter"], a["gtol"], a["atol"], a["max_linesearch_steps"])
    with _precision(a["matmul_precision"]):
        run = _solve_arrays.compile(*args, **static)
    return lambda: _as_result(problem, run(*args))


def _batch_boundary(name: str, value, B: int | None, n: int) -> Array:
    """(B, n) or (B, 3, n) boundary values as (B, 3, n); any other shape raises naming ``name``."""
    a = jnp.asarray(value, float)
    if a.ndim == 2 and a.shape[1] == n:
        a = jnp.concatenate([a[:, None], jnp.zeros((a.shape[0], 2, n), a.dtype)], axis=1)
    if a.ndim != 3 or a.shape[1:] != (3, n) or (B is not None and a.shape[0] != B):
        rows = "B" if B is None else str(B)
        raise ValueError(f"{name}: expected shape ({rows}, {n}) or ({rows}, 3, {n}), got {jnp.shape(value)}")
    return a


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
    slots: int | str | None = "auto",
    matmul_precision: str | None = "float32",
) -> Result:
    """Solve one problem per (start, goal[, duration]) in one compiled call; no Python loop.

    starts, goals: (B, nc) or (B, 3, nc); durations: (B,) or None (the problem's). Each member
    has its own status and iteration count: members with NaN boundary values end with
    ``Status.NON_FINITE``, members with a non-positive duration with ``Status.INVALID_INPUT``
    (cost NaN), and neither touches the others.

    devices: None (the default device), "all" (``jax.devices()``: every device of every
    process) or a 1-d ``jax.sharding.Mesh``: the batch axis is split across the mesh with
    ``jax.shard_map``, each device running its own while-loops (no per-iteration
    synchronisation). The batch is padded to a multiple of the device count with copies of
    member 0, which are dropped again, so the result is in the caller's order and equals the
    unsharded one. In a run of several processes (``jax.distributed.initialize``; docs/
    optimization.md §7) every process calls solve_batch eagerly with the same full inputs and
    gets the whole batch back as ordinary arrays.

    slots: an int W < B runs a pool of W solver slots, a slot taking the next member as soon as
    its own stops, so the work is the members' iterations summed rather than B times the most
    any member needs (each member's own iterates; on a mesh, W slots per device); worth it
    where iteration counts vary and B is well above the batch size at which the device is busy
    (docs/optimization.md §5). None (or W >= B) solves all members side by side, each pass of
    the vmapped loop costing the whole batch until its slowest member stops. "auto" (the
    default): a pool of 16 slots on a CPU where a device's share of the batch is at least
    64 members, the vmapped batch elsewhere.
    As between batches of different sizes, a member whose iterates are sensitive to rounding
    (an indefinite Hessian early on) may take another path: batched products sum in an order
    that depends on the batch's width.

    matmul_precision: as in :func:`solve`.
    """
    max_iter, max_ls = _check_args(method, derivatives, hessian, max_iter, gtol, atol, max_linesearch_steps)
    slots = _check_slots(slots)
    nc = problem.num_coordinates
    starts = _batch_boundary("starts", starts, None, nc)
    B = starts.shape[0]
    goals = _batch_boundary("goals", goals, B, nc)
    if durations is None:
        durations = jnp.full(B, problem.duration)
    durations = jnp.asarray(durations, float)
    if durations.shape != (B,):
        raise ValueError(f"durations: expected shape ({B},), got {durations.shape}")
    if devices is None:
        slots = _resolved_slots(slots, default_platform(), B)
        with _precision(matmul_precision):
            *out, history = _batched_arrays(
                problem, starts, goals, durations, gtol, atol, method=method,
                derivatives=derivatives, hessian=hessian, max_iter=max_iter, max_ls=max_ls, slots=slots)
        return _with_problem(Result(*out, History(*history), None), problem, starts, goals, durations)

    mesh = _mesh(devices)
    k = mesh.devices.size
    pad = (-B) % k
    slots = _resolved_slots(slots, mesh.devices.flat[0].platform, (B + pad) // k)
    args = (method, derivatives, hessian, max_iter, gtol, atol, max_ls, slots)
    padded = [jnp.concatenate([a, jnp.repeat(a[:1], pad, 0)]) for a in (starts, goals, durations)]
    split = PartitionSpec(mesh.axis_names[0])
    with _precision(matmul_precision):
        res = _sharded(_on_mesh(problem, mesh, PartitionSpec()), *_on_mesh(padded, mesh, split),
                       mesh, *args)
    res = jax.tree_util.tree_map(lambda a: a[:B], _gathered(res, mesh))
    return _with_problem(res, problem, starts, goals, durations)


def multistart_guesses(problem: MinEffortProblem, num_starts: int, seed: int = 0,
                       spread: float = 0.25) -> np.ndarray:
    """(num_starts, P) initial guesses: the straight line first, then the straight line with
    every free control point moved by a normal draw of standard deviation ``spread`` times the
    coordinate's range (its joint range where finite, else max(|goal - start|, 1)). The
    duration (free time) is not perturbed. Deterministic for a seed."""
    num_starts = check_count("num_starts", num_starts)
    seed = check_count("seed", seed, 0)
    check_nonnegative("spread", spread)
    line = np.asarray(problem.initial_guess())
    nc, kf = problem.num_coordinates, problem.spline.num_free
    rng_ = np.asarray(problem.dynamics.coordinate_range, dtype=float)
    width = rng_[:, 1] - rng_[:, 0]
    span = np.maximum(np.abs(np.asarray(problem.goal[0] - problem.start[0])), 1.0)
    sigma = spread * np.where(np.isfinite(width), width, span)  # (nc,)
    noise = np.random.default_rng(seed).normal(size=(int(num_starts), kf, nc)) * sigma
    noise[0] = 0.0
    guesses = np.repeat(line[None], int(num_starts), axis=0)
    guesses[:, : kf * nc] += noise.reshape(int(num_starts), kf * nc)
    return guesses


def solve_multistart(
    problem: MinEffortProblem,
    num_starts: int = 16,
    seed: int = 0,
    method: str = "newton",
    derivatives: str = "analytic",
    *,
    spread: float = 0.25,
    hessian: str = "exact",
    max_iter: int = 200,
    gtol: float = 1e-8,
    atol: float = 0.0,
    max_linesearch_steps: int = 40,
    matmul_precision: str | None = "float32",
) -> tuple[Result, Result]:
    """Solve from ``num_starts`` initial guesses (:func:`multistart_guesses`) in one vmapped
    call (in parallel on a GPU) and return (best, members): the converged member of least cost
    as a single :class:`Result` (the least finite cost if none converged), and every member as a
    batched Result (leading axis num_starts; member 0 started from the straight line)."""
    max_iter, max_ls = _check_args(method, derivatives, hessian, max_iter, gtol, atol, max_linesearch_steps)
    inits = jnp.asarray(multistart_guesses(problem, num_starts, seed, spread))
    args = (method, derivatives, hessian, max_iter, gtol, atol, max_ls)
    with _precision(matmul_precision):
        members = _from_inits(problem, inits, *args)
    cost = np.asarray(members.cost)
    ok = np.asarray(members.converged) & np.isfinite(cost)
    pool = ok if ok.any() else np.isfinite(cost)
    best = int(np.argmin(np.where(pool, cost, np.inf))) if pool.any() else 0
    return members.member(best), members


@stored_jit(static_argnames=("method", "derivatives", "hessian", "max_iter", "max_ls"),
            store=False)
def _from_inits(problem, inits, method, derivatives, hessian, max_iter, gtol, atol, max_ls):
    one = lambda th: _solve(problem, th, method, derivatives, hessian, max_iter, gtol, atol, max_ls)
    return jax.vmap(one)(inits)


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


def _on_mesh(tree, mesh: Mesh, spec: PartitionSpec):
    """The arrays of ``tree`` laid out on ``mesh`` as ``spec`` says. On a mesh of one process's
    devices they are returned as they are (jit places them); on a mesh spanning processes each
    becomes a global array built from this process's copy, which every process holds in full."""
    if not mesh.is_multi_process:
        return tree
    sharding = NamedSharding(mesh, spec)

    def place(a):
        a = np.asarray(a)
        return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])

    return jax.tree_util.tree_map(place, tree)


def _gathered(tree, mesh: Mesh):
    """The arrays of ``tree`` (outputs of a program over ``mesh``) as this process's arrays: on
    a mesh spanning processes each is gathered whole onto every process."""
    if not mesh.is_multi_process:
        return tree
    return jax.tree_util.tree_map(jnp.asarray, multihost_utils.process_allgather(tree, tiled=True))


def _with_problem(res: Result, problem, starts, goals, durations) -> Result:
    """Attach the batched problem (boundary values per member) to a batch result."""
    batched = jax.vmap(lambda s, g, T: problem.with_boundary(s, g, T))(starts, goals, durations)
    return replace(res, problem=batched)


@stored_jit(static_argnames=("mesh", "method", "derivatives", "hessian", "max_iter", "max_ls",
                             "slots"), store=False)
def _sharded(problem, starts, goals, durations, mesh, method, derivatives, hessian, max_iter, gtol,
             atol, max_ls, slots):
    spec = PartitionSpec(mesh.axis_names[0])

    def local(p, s, g, T, gtol, atol):
        r = _batched_impl(p, s, g, T, method, derivatives, hessian, max_iter, gtol, atol, max_ls,
                          slots)
        return replace(r, problem=None)

    f = jax.shard_map(local, mesh=mesh, in_specs=(PartitionSpec(), spec, spec, spec,
                                                  PartitionSpec(), PartitionSpec()),
                      out_specs=spec, check_vma=False)
    return f(problem, starts, goals, durations, gtol, atol)


def _batched_impl(problem, starts, goals, durations, method, derivatives, hessian, max_iter, gtol, atol,
                  max_ls, slots=None):
    """The batch's solves: vmapped, or by a pool of ``slots`` solver slots (:func:`_pooled`)
    where that is fewer than the batch."""
    if slots is not None and slots < starts.shape[0]:
        out = _pooled(problem, starts, goals, durations, gtol, atol, slots, method, derivatives,
                      hessian, max_iter, max_ls)
        return Result(*out, None)

    def one(s, g, T):
        p = problem.with_boundary(s, g, T)
        return _solve(p, p.initial_guess(), method, derivatives, hessian, max_iter, gtol, atol,
                      max_ls)

    return jax.vmap(one)(starts, goals, durations)


@stored_jit(static_argnames=("method", "derivatives", "hessian", "max_iter", "max_ls", "slots"))
def _batched_arrays(problem, starts, goals, durations, gtol, atol, *, method, derivatives, hessian,
                    max_iter, max_ls, slots):
    """The batch's arrays, as :func:`_solve_arrays` (each with the leading batch axis)."""
    r = _batched_impl(problem, starts, goals, durations, method, derivatives, hessian, max_iter,
                      gtol, atol, max_ls, slots)
    return (r.params, r.cost, r.grad_norm, r.status, r.iterations, tuple(r.history))
