"""solve_multistart: deterministic guesses, member 0 is the plain solve, the best member is the
least-cost converged one, and on the two-link lift it finds the lower-effort branch."""

import jax
import numpy as np
import pytest

import lie_opt
from tolerances import assert_close

PI = np.pi


@pytest.fixture(scope="module")
def lift():
    return lie_opt.MinEffortProblem(lie_opt.models.two_link(), [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, 9)


def test_multistart_finds_the_lower_branch_of_the_lift(lift):
    best, members = lie_opt.solve_multistart(lift, num_starts=8, seed=0)
    single = lie_opt.solve(lift)
    assert members.cost.shape == (8,)
    assert_close(members.params[0], single.params, "batch_vs_solo", "member 0 = the plain solve")
    converged = np.asarray(members.converged)
    costs = np.asarray(members.cost)
    assert float(best.cost) == costs[converged].min() and bool(best.converged)
    # The straight-line guess leads to one branch (352.946); another has lower effort.
    assert float(best.cost) < float(single.cost) - 10.0
    again, _ = lie_opt.solve_multistart(lift, num_starts=8, seed=0)
    assert np.array_equal(np.asarray(again.params), np.asarray(best.params))


def test_multistart_guesses_are_seeded_and_scaled(lift):
    g0 = lie_opt.optimize.multistart_guesses(lift, 5, seed=3, spread=0.1)
    g1 = lie_opt.optimize.multistart_guesses(lift, 5, seed=3, spread=0.1)
    g2 = lie_opt.optimize.multistart_guesses(lift, 5, seed=4, spread=0.1)
    assert np.array_equal(g0, g1) and not np.array_equal(g0, g2)
    assert np.array_equal(g0[0], np.asarray(lift.initial_guess()))
    # No joint range on the lift: the scale is max(|goal - start|, 1) = pi for joint 1.
    dev = (g0[1:] - g0[0]).reshape(4, -1, 2)
    assert 0.05 * PI < np.std(dev[..., 0]) < 0.2 * PI and np.std(dev[..., 1]) < 0.2
    with pytest.raises(ValueError, match="num_starts"):
        lie_opt.solve_multistart(lift, num_starts=0)
