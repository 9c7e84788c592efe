"""B-spline trajectories whose control points are the optimization variables.

Each joint is q_j(t) = sum_m B_m(s) c_mj with normalized time s = t / T in [0, 1], a clamped,
uniform knot vector and degree d (the paper's cubic, d = 3), eqs. [5]-[7] of Lee et al. (2005);
docs/trajectories.md. The basis and its first two s-derivatives at the Gauss-Legendre quadrature
nodes are constant matrices, built once with numpy outside jit. Boundary values q, qd, qdd at
t = 0 and t = T fix the first and last three control points of each joint; the K - 6 middle ones
are the free parameters. Everything that depends on the duration T (a possible optimization
variable) is jittable and differentiable in T and in the free control points.

Shapes: K control points, n joints, N quadrature nodes (N = (K - d) * nodes_per_span).
Control points are stored (K, n); basis tensors (3, N, K) with axis 0 = (value, d/ds, d2/ds2).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from .pytree import device_array, pytree_dataclass, static_field

__all__ = [
    "Spline",
    "make_spline",
    "basis_at",
    "control_points",
    "free_from_control_points",
    "free_basis",
    "linear_guess",
    "evaluate",
]

# Control points fixed by each boundary: q, qd, qdd at one end involve exactly three of them.
_NUM_BC = 3


@pytree_dataclass
class Spline:
    """A clamped, uniform B-spline on s in [0, 1], with its quadrature; build with `make_spline`.

    Attributes:
      degree: d >= 3 (static).
      num_control_points: K >= max(6, d + 1) per joint (static).
      knots: (K + d + 1,) clamped uniform knot vector on [0, 1].
      nodes: (N,) Gauss-Legendre nodes in s, `nodes_per_span` on each of the K - d knot spans.
      weights: (N,) quadrature weights, summing to 1, so that
        integral_0^T f(t) dt = T * sum_k weights[k] f(T * nodes[k]).
      basis: (3, N, K) B_m(s_k), dB_m/ds(s_k), d2B_m/ds2(s_k) (eqs. [5]-[7]).
      boundary: (2, 3, 3) lower-triangular blocks of the basis at the ends, rows (value, d/ds,
        d2/ds2): boundary[0][r, j] = D^r B_j(0) for j = 0, 1, 2, and boundary[1][r, j] =
        D^r B_{K-1-j}(1) (columns reversed so that this block is lower triangular too).
    """

    degree: int = static_field()
    num_control_points: int = static_field()
    knots: jax.Array
    nodes: jax.Array
    weights: jax.Array
    basis: jax.Array
    boundary: jax.Array

    @property
    def num_free(self) -> int:
        """K - 6: free control points per joint."""
        return self.num_control_points - 2 * _NUM_BC

    @property
    def num_spans(self) -> int:
        """K - d: number of non-empty knot spans."""
        return self.num_control_points - self.degree


# ----------------------------------------------------------------------------------------------
# numpy construction (outside jit)


def _clamped_uniform_knots(num_control_points: int, degree: int) -> np.ndarray:
    """(K + d + 1,): d + 1 zeros, K - d - 1 uniform interior knots, d + 1 ones."""
    interior = np.arange(1, num_control_points - degree) / (num_control_points - degree)
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def _safe_inv(x: np.ndarray) -> np.ndarray:
    # Repeated knots give zero-width supports; Cox-de Boor's convention is 0/0 = 0.
    out = np.zeros_like(x)
    np.divide(1.0, x, out=out, where=x > 0)
    return out


def _basis_and_derivatives(
    knots: np.ndarray, degree: int, s: np.ndarray, num_derivatives: int = 2
) -> np.ndarray:
    """(num_derivatives + 1, M, K): D^r B_m(s_i) by the Cox-de Boor recursion (Piegl-Tiller 2.5).

    s: (M,) in [knots[0], knots[-1]]; the right end belongs to the last non-empty span, so the
    basis is continuous from the left at s = 1.
    """
    s = np.asarray(s, dtype=np.float64)
    num_basis = len(knots) - degree - 1
    # Degree 0: indicator of the span containing s, clipped to the non-empty spans d .. K-1.
    span = np.clip(np.searchsorted(knots, s, side="right") - 1, degree, num_basis - 1)
    tables = [np.zeros((s.size, len(knots) - 1))]
    tables[0][np.arange(s.size), span] = 1.0
    for p in range(1, degree + 1):
        prev = tables[-1]
        i = np.arange(len(knots) - 1 - p)
        left = (s[:, None] - knots[i]) * _safe_inv(knots[i + p] - knots[i])
        right = (knots[i + p + 1] - s[:, None]) * _safe_inv(knots[i + p + 1] - knots[i + 1])
        tables.append(left * prev[:, :-1] + right * prev[:, 1:])

    def derivative(order: int, p: int) -> np.ndarray:
        # D^r N_{i,p} = p (D^{r-1} N_{i,p-1} / (u_{i+p} - u_i) - D^{r-1} N_{i+1,p-1} / (...)).
        if order == 0:
            return tables[p]
        lower = derivative(order - 1, p - 1)
        i = np.arange(len(knots) - 1 - p)
        a = _safe_inv(knots[i + p] - knots[i])
        b = _safe_inv(knots[i + p + 1] - knots[i + 1])
        return p * (lower[:, :-1] * a - lower[:, 1:] * b)

    return np.stack([derivative(r, degree) for r in range(num_derivatives + 1)])


def make_spline(num_control_points: int = 9, degree: int = 3, nodes_per_span: int = 4) -> Spline:
    """Build the spline: knots, quadrature, basis (3, N, K) and boundary blocks (eqs. [5]-[7]).

    Args:
      num_control_points: K per joint, K >= 6 (three fixed at each end) and K >= degree + 1.
      degree: d >= 3, so that q, qd, qdd are continuous.
      nodes_per_span: Gauss-Legendre nodes per knot span; exact for polynomials of degree
        <= 2 * nodes_per_span - 1 on each span.

    Returns:
      Spline with N = (K - d) * nodes_per_span quadrature nodes.
    """
    for name, value in [
        ("num_control_points", num_control_points),
        ("degree", degree),
        ("nodes_per_span", nodes_per_span),
    ]:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an int, got {value!r}")
    if degree < 3:
        raise ValueError(f"degree must be >= 3 (continuous qdd), got {degree}")
    if num_control_points < 2 * _NUM_BC:
        raise ValueError(
            f"num_control_points must be >= 6 (three fixed by each boundary), got "
            f"{num_control_points}"
        )
    if num_control_points < degree + 1:
        raise ValueError(
            f"num_control_points must be >= degree + 1 = {degree + 1}, got {num_control_points}"
        )
    if nodes_per_span < 1:
        raise ValueError(f"nodes_per_span must be >= 1, got {nodes_per_span}")
    num_control_points, degree = int(num_control_points), int(degree)

    knots = _clamped_uniform_knots(num_control_points, degree)
    breaks = knots[degree : num_control_points + 1]  # (K - d + 1,) span end points
    x, w = np.polynomial.legendre.leggauss(int(nodes_per_span))
    lo, hi = breaks[:-1, None], breaks[1:, None]
    nodes = (0.5 * (hi - lo) * x + 0.5 * (hi + lo)).ravel()
    weights = (0.5 * (hi - lo) * w).ravel()
    basis = _basis_and_derivatives(knots, degree, nodes)

    ends = _basis_and_derivatives(knots, degree, np.array([0.0, 1.0]))  # (3, 2, K)
    start_block = ends[:, 0, :_NUM_BC]
    goal_block = ends[:, 1, ::-1][:, :_NUM_BC]
    # With clamped knots D^r B_j(0) = 0 for j > r (and mirrored at s = 1); the recursion gives
    # exact zeros there, and tril drops any rounding so the solve is strictly triangular.
    boundary = np.stack([np.tril(start_block), np.tril(goal_block)])

    return Spline(
        degree=degree,
        num_control_points=num_control_points,
        knots=device_array(knots),
        nodes=device_array(nodes),
        weights=device_array(weights),
        basis=device_array(basis),
        boundary=device_array(boundary),
    )


def basis_at(spline: Spline, s: np.ndarray) -> np.ndarray:
    """(3, M, K): B_m, dB_m/ds, d2B_m/ds2 at normalized times s (M,) in [0, 1] (numpy, no jit).

    Use with `evaluate(..., basis=basis_at(spline, t / T))` to resample on any time grid.
    """
    s = np.atleast_1d(np.asarray(s, dtype=np.float64))
    if s.ndim != 1:
        raise ValueError(f"s must be a scalar or 1-D array of normalized times, got shape {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s < 0.0) or np.any(s > 1.0):
        raise ValueError("s must lie in [0, 1] (normalized time t / duration)")
    return _basis_and_derivatives(np.asarray(spline.knots), spline.degree, s)


# ----------------------------------------------------------------------------------------------
# jittable maps between free parameters, control points and trajectories


def _check_boundary(name: str, x: jax.Array, num_joints: int | None = None) -> None:
    if x.ndim != 2 or x.shape[0] != 3 or (num_joints is not None and x.shape[1] != num_joints):
        want = f"(3, {num_joints})" if num_joints is not None else "(3, n)"
        raise ValueError(f"{name} must have shape {want} with rows (q, qd, qdd), got {x.shape}")


def _check_duration(duration: jax.Array) -> jax.Array:
    duration = jnp.asarray(duration)
    if duration.ndim != 0:
        raise ValueError(f"duration must be a scalar, got shape {duration.shape}")
    try:
        value = float(duration)
    except jax.errors.ConcretizationTypeError:
        return duration  # traced (jit/grad/vmap): it may be an optimization variable
    if not value > 0.0:
        raise ValueError(f"duration must be positive, got {value}")
    return duration


def control_points(
    spline: Spline, free: jax.Array, start: jax.Array, goal: jax.Array, duration: jax.Array
) -> jax.Array:
    """(K, n) control points: the free ones in the middle, the first/last three set by the BCs.

    Solves, per joint, the triangular systems (eq. [6] at s = 0 and s = 1)
      sum_j D^r B_j(0) c_j = T^r * start[r],   sum_j D^r B_{K-1-j}(1) c_{K-1-j} = T^r * goal[r],
    r = 0, 1, 2, since d/dt = (1/T) d/ds. Jittable; differentiable in free and duration.

    Args:
      spline: from `make_spline`.
      free: (K - 6, n) middle control points.
      start, goal: (3, n) rows (q, qd, qdd) at t = 0 and t = T.
      duration: scalar T > 0 (checked when concrete).
    """
    free = jnp.asarray(free)
    start, goal = jnp.asarray(start), jnp.asarray(goal)
    _check_boundary("start", start)
    num_joints = start.shape[1]
    _check_boundary("goal", goal, num_joints)
    if free.shape != (spline.num_free, num_joints):
        raise ValueError(
            f"free must have shape (K - 6, n) = ({spline.num_free}, {num_joints}), got {free.shape}"
        )
    duration = _check_duration(duration)

    scale = jnp.stack([jnp.ones_like(duration), duration, duration**2])[:, None]  # (3, 1)
    c_start = jsl.solve_triangular(spline.boundary[0], scale * start, lower=True)
    c_goal = jsl.solve_triangular(spline.boundary[1], scale * goal, lower=True)[::-1]
    dtype = jnp.result_type(c_start, free)
    return jnp.concatenate([c_start.astype(dtype), free.astype(dtype), c_goal.astype(dtype)])


def free_from_control_points(ctrl: jax.Array) -> jax.Array:
    """(K - 6, n): the free (middle) rows of control points ctrl (K, n)."""
    if jnp.ndim(ctrl) != 2 or jnp.shape(ctrl)[0] < 2 * _NUM_BC:
        raise ValueError(f"ctrl must have shape (K, n) with K >= 6, got {jnp.shape(ctrl)}")
    return ctrl[_NUM_BC:-_NUM_BC]


def free_basis(spline: Spline) -> jax.Array:
    """(3, N, K - 6): basis columns of the free control points, i.e. d(q, dq/ds, d2q/ds2)_k / d free.

    For one joint, dq(s_k)/dfree_m = free_basis(spline)[0, k, m]; divide rows 1 and 2 by T and
    T^2 for physical-time derivatives.
    """
    return spline.basis[:, :, _NUM_BC : spline.num_control_points - _NUM_BC]


def linear_guess(spline: Spline, start: jax.Array, goal: jax.Array) -> jax.Array:
    """(K - 6, n): free control points of the straight line from start[0] to goal[0].

    The control points of a linear function are its values at the Greville abscissae
    g_i = (u_{i+1} + ... + u_{i+d}) / d, which reproduces the line exactly. Only q rows of
    start, goal (3, n) are used; the boundary control points still come from `control_points`.
    """
    concrete = not any(isinstance(a, jax.core.Tracer) for a in (start, goal, spline.knots))
    xp = np if concrete else jnp  # concrete values: numpy, no op-by-op dispatch
    start, goal = xp.asarray(start), xp.asarray(goal)
    _check_boundary("start", start)
    _check_boundary("goal", goal, start.shape[1])
    d, num = spline.degree, spline.num_control_points
    knots = xp.asarray(spline.knots)
    windows = xp.stack([knots[i + 1 : i + d + 1] for i in range(num)])  # (K, d)
    greville = xp.mean(windows, axis=1)[_NUM_BC : num - _NUM_BC, None]  # (K - 6, 1)
    return jnp.asarray(start[0] + greville * (goal[0] - start[0]))


def evaluate(
    spline: Spline, ctrl: jax.Array, duration: jax.Array, basis: jax.Array | None = None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """q, qd, qdd, each (M, n), in physical time (eqs. [5]-[7]; d/dt = (1/T) d/ds).

    Args:
      spline: from `make_spline`.
      ctrl: (K, n) control points, e.g. from `control_points`.
      duration: scalar T > 0 (checked when concrete).
      basis: (3, M, K), defaults to the quadrature basis (M = N); or one from `basis_at`.
    """
    ctrl = jnp.asarray(ctrl)
    if ctrl.ndim != 2 or ctrl.shape[0] != spline.num_control_points:
        raise ValueError(
            f"ctrl must have shape (K, n) with K = {spline.num_control_points}, got {ctrl.shape}"
        )
    basis = spline.basis if basis is None else jnp.asarray(basis)
    if basis.ndim != 3 or basis.shape[0] != 3 or basis.shape[2] != spline.num_control_points:
        raise ValueError(
            f"basis must have shape (3, M, {spline.num_control_points}), got {basis.shape}"
        )
    duration = _check_duration(duration)
    q = basis[0] @ ctrl
    qd = (basis[1] @ ctrl) / duration
    qdd = (basis[2] @ ctrl) / duration**2
    return q, qd, qdd
