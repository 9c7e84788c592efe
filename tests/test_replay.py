"""lie_opt.replay: the two-link optimum simulated by MuJoCo (and MJX) under its own torques tracks
the plan, with an error that shrinks with the step as RK4's should (MuJoCo's forward dynamics is
the independent oracle of lie_opt's inverse dynamics); a batch replays member by member as its
solo solves; bad arguments are refused."""

import dataclasses

import numpy as np
import pytest

import lie_opt


@pytest.fixture(scope="module")
def replayed(newton_solution):
    return {steps: lie_opt.replay(newton_solution, steps=steps) for steps in (250, 500)}


def test_mujoco_replay_tracks_the_plan(replayed, newton_solution):
    rp = replayed[500]
    assert rp.q.shape == rp.q_planned.shape == (501, 2) and rp.times[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(rp.q[0], [-np.pi / 2, 0.0], atol=1e-12)
    assert rp.max_error < 1e-5, rp.max_error  # measured 1.7e-6 at 500 steps
    assert rp.final_error <= rp.max_error
    # The error is the integrator's: halving the step cuts it by more than 4 (RK4 across the
    # spline's knots, where the torque's third derivative jumps, is third order: ~8).
    assert replayed[250].max_error > 4 * rp.max_error


def test_wrong_torques_do_not_track(newton_solution, lift):
    # Replaying the optimum on a model whose links are 5 % heavier than the simulated one (the
    # planned torques then no longer produce the planned motion) is caught by the error.
    heavy = lift.dynamics.model.replace(inertias=1.05 * lift.dynamics.model.inertias)
    r = dataclasses.replace(newton_solution, problem=newton_solution.problem.with_model(heavy))
    assert lie_opt.replay(r, steps=250).max_error > 1e-2


def test_mjx_replay_equals_mujoco(replayed, newton_solution):
    rp = lie_opt.replay(newton_solution, "mjx", steps=250)
    np.testing.assert_allclose(rp.q, replayed[250].q, atol=1e-10)


def test_link_wrenches_are_replayed(lift):
    """A motion planned against a constant wrench on link 2 (f_ext) tracks when the replay applies
    the wrench's generalized forces at the simulated configuration (MuJoCo and MJX alike); a
    replay that left them out would miss the plan and fail here (tools/mutation_check.py,
    replay_ignores_wrenches)."""
    F = np.zeros((2, 6))
    F[1] = [0.0, 0.0, 0.5, 1.5, 0.0, -2.0]  # moment, force in link 2's frame
    model = lift.dynamics.model
    problem = lie_opt.MinEffortProblem(model, lift.start[0], lift.goal[0], 1.0, f_ext=F)
    res = lie_opt.solve(problem, max_iter=50)
    rp = lie_opt.replay(res, steps=250)
    assert rp.max_error < 1e-4, rp.max_error
    np.testing.assert_allclose(lie_opt.replay(res, "mjx", steps=250).q, rp.q, atol=1e-10)


def test_batch_replay_equals_member_replays(lift):
    starts = np.array([[-np.pi / 2, 0.0], [-1.0, 0.5], [0.2, -0.3]])
    goals = np.array([[np.pi / 2, 0.0], [1.0, 0.0], [1.2, 0.4]])
    res = lie_opt.solve_batch(lift, starts, goals, max_iter=30)
    batch = lie_opt.replay(res, "mjx", steps=200)
    assert batch.q.shape == (3, 201, 2) and batch.max_error.shape == (3,)
    for k in range(3):
        solo = lie_opt.replay(res, "mujoco", steps=200, i=k)
        np.testing.assert_allclose(batch.q[k], solo.q, atol=1e-10)
        assert solo.max_error < 1e-4


@pytest.mark.parametrize("kwargs, message", [
    (dict(engine="bullet"), r"^engine: expected one of \('mujoco', 'mjx'\), got 'bullet'"),
    (dict(steps=0), r"^steps: must be >= 1, got 0"),
])
def test_bad_arguments(newton_solution, kwargs, message):
    with pytest.raises(ValueError, match=message):
        lie_opt.replay(newton_solution, **kwargs)


def test_hand_built_model_is_refused(newton_solution, lift):
    bare = lift.dynamics.model.replace(source=None)
    r = dataclasses.replace(newton_solution, problem=lie_opt.MinEffortProblem(bare, lift.start[0], lift.goal[0], 1.0))
    with pytest.raises(ValueError, match=r"^result: its model was built by hand"):
        lie_opt.replay(r)


@pytest.mark.slow
def test_closed_chain_replay_tracks_the_plan():
    cs = lie_opt.models.case_study("closed_chain")
    p = lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                 cs["num_control_points"], **cs["closed_kwargs"])
    rp = lie_opt.replay(lie_opt.solve(p, "newton"), steps=500)
    assert rp.max_error < 1e-5, rp.max_error  # measured 5.9e-7: MuJoCo's soft loop closure


def test_strong_joint_damping_shortens_the_step(two_link_xml):
    # Damping 2000 N m s/rad on links of ~0.3 kg m^2: explicit RK4 at the default 1000 steps
    # (dt * b/m ~ 6, past RK4's stability limit 2.8) would blow up; replay takes more steps.
    from pathlib import Path

    xml = Path(two_link_xml).read_text().replace('damping="0"', 'damping="2000"')
    problem = lie_opt.MinEffortProblem(lie_opt.load_mjcf(xml), [-np.pi / 2, 0.0], [np.pi / 2, 0.0], 1.0)
    rp = lie_opt.replay(lie_opt.solve(problem, max_iter=50, throw=False))
    assert len(rp.times) > 1001 and rp.max_error < 1e-6, (len(rp.times), rp.max_error)
