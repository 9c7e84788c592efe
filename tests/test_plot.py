"""Figures of solved motions (lie_opt.plot): every figure and the GIF are written and not blank,
a batch result needs its member named, and the user's matplotlib backend is left alone."""

import matplotlib
import numpy as np
import pytest
from PIL import Image

import lie_opt


def _not_blank(path):
    img = np.asarray(Image.open(path).convert("L"), dtype=float)
    return img.std() > 1.0


def test_figures_and_animation_are_written(tmp_path, lift, newton_solution):
    import lie_opt.plot as plot

    backend = matplotlib.get_backend()
    few = lie_opt.solve(lift, "steepest_descent", max_iter=5, throw=False)
    paths = [
        plot.save(plot.trajectory_figure(newton_solution), tmp_path / "traj.png"),
        plot.save(plot.convergence_figure({"newton": newton_solution, "sd": few}), tmp_path / "conv.png"),
        plot.save(plot.motion_figure(newton_solution), tmp_path / "motion.png"),
        plot.animate(newton_solution, tmp_path / "motion.gif", num_frames=4),
    ]
    for p in paths:
        assert _not_blank(p), p
    assert Image.open(paths[-1]).n_frames == 4
    assert matplotlib.get_backend() == backend


def test_batch_results_need_a_member(lift):
    import lie_opt.plot as plot

    batch = lie_opt.solve_batch(lift, np.zeros((2, 2)), np.ones((2, 2)), max_iter=3)
    with pytest.raises(ValueError, match="i:"):
        plot.trajectory_figure(batch)
    with pytest.raises(ValueError, match="i:"):
        batch.sample()
    assert batch.sample(num=5, i=1)["q"].shape == (5, 2)
