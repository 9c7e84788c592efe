"""Tests for lie_opt.closed's loop kinematics (closure.py): the constraint Jacobian's
derivatives of first to third order (the Appendix identities applied recursively) against
nested autodiff, their symmetry, the family-broadcast jet, and the closure-row selection's
bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lie_opt import closed
from lie_opt._src import closure
from tolerances import assert_close


def test_constraint_jacobian_derivatives_vs_autodiff(arm):
    """Appendix [79]-[86] applied recursively: dJ[u], d2J[u, v], d3J[u, v, w] against nested jvp's
    of J at a generic (open) q; symmetry; the family-broadcast jet against single directions."""
    rng = np.random.default_rng(2)
    q, u, v, w = (jnp.asarray(rng.normal(size=arm.n)) for _ in range(4))
    J = lambda q: closed.constraint_jacobian(arm, q)
    jvp = lambda f, d: (lambda q: jax.jvp(f, (q,), (d,))[1])

    @jax.jit
    def f(q, u, v, w):
        jet = closed.constraint_jacobian_jet(arm, q, jnp.stack([u, v, w]))
        fam = closure.jacobian_jet(arm, *closure.loop_frames(arm, q), [jnp.stack([u, w]), v[None]])
        return (jet, jvp(J, u)(q), jvp(jvp(J, u), v)(q), jvp(jvp(jvp(J, u), v), w)(q),
                closed.constraint_jacobian_second_derivative(arm, q, v, u),
                closed.constraint_jacobian_jet(arm, q, jnp.stack([w, u, v]))[7], fam[3])

    jet, d1_ad, d2_ad, d3_ad, d2_swap, d3_perm, fam = f(q, u, v, w)
    assert_close(jet[0], J(q), "analytic_vs_autodiff", "J")
    assert_close(jet[1], d1_ad, "analytic_vs_autodiff", "dJ[u]")
    assert_close(jet[3], d2_ad, "analytic_vs_autodiff", "d2J[u, v]")
    assert_close(jet[7], d3_ad, "analytic_vs_autodiff", "d3J[u, v, w]")
    assert_close(d2_swap, jet[3], "derivative_symmetry", "d2J symmetric")
    assert_close(d3_perm, jet[7], "derivative_symmetry", "d3J symmetric")
    # families (u, w) x (v): entries d2J[u, v] and d2J[w, v]
    assert_close(fam[0, 0], jet[3], "analytic_vs_autodiff", "family jet d2J[u, v]")
    assert_close(fam[1, 0], jvp(jvp(J, w), v)(q), "analytic_vs_autodiff", "family jet d2J[w, v]")


def test_select_rows_rejects_more_independent_joints_than_the_loops_leave_free(four_bar):
    with pytest.raises(ValueError, match="inconsistent numbers of constraints and dependent joints"):
        closed.ClosedChainDynamics(four_bar.replace(actuated=(0, 1, 2)), independent=("crank", "coupler"))
