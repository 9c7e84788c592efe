"""lie_opt.render: the two-link optimum rendered headless by MuJoCo (frames not blank, the robot
in view in every frame, the ghost drawn), written to GIF and MP4 and read back; bad arguments."""

import dataclasses

import numpy as np
import pytest

import lie_opt


@pytest.fixture(scope="module")
def frames(newton_solution):
    try:
        return lie_opt.render.render_frames(newton_solution, num_frames=6, width=160, height=120)
    except Exception as e:  # no OpenGL context on this machine (MUJOCO_GL=egl needs libEGL)
        if "gl" in str(e).lower() or "egl" in str(e).lower():
            pytest.skip(f"no headless OpenGL context: {e}")
        raise


def _robot_mask(frames):
    """Pixels that are not the painted backdrop (a vertical gradient, one colour per row)."""
    backdrop = frames[:, :, :1, :]  # column 0 is backdrop in these framed views
    return np.any(frames != backdrop, axis=-1)


def test_frames_show_the_robot_in_view(frames):
    assert frames.shape == (6, 120, 160, 3) and frames.dtype == np.uint8
    mask = _robot_mask(frames)
    for k, m in enumerate(mask):
        assert m.sum() > 30, f"frame {k}: robot not drawn ({m.sum()} pixels)"
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        # framed: the robot does not touch the image border
        assert rows[0] > 0 and rows[-1] < 119 and cols[0] > 0 and cols[-1] < 159, f"frame {k} cut off"
    # the arm moves: first and last frames differ where the robot is
    assert (mask[0] != mask[-1]).sum() > 30


def test_ghost_of_the_initial_guess_is_drawn(newton_solution, frames):
    solo = lie_opt.render.render_frames(newton_solution, num_frames=6, width=160, height=120, initial=False)
    # Mid-motion the straight-line guess is elsewhere: the overlay adds pixels of the ghost.
    assert _robot_mask(frames)[3].sum() > _robot_mask(solo)[3].sum() + 20


def test_gif_and_mp4_round_trip(frames, tmp_path):
    import av
    from PIL import Image

    gif = lie_opt.render.write_video(frames, tmp_path / "m.gif", fps=10)
    with Image.open(gif) as im:
        assert im.n_frames == len(frames) and im.size == (160, 120)
    mp4 = lie_opt.render.write_video(frames, tmp_path / "m.mp4", fps=10)
    with av.open(mp4) as c:
        decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(decoded) == len(frames) and decoded[0].shape == (120, 160, 3)
    assert np.abs(decoded[2].astype(int) - frames[2]).mean() < 8  # lossy, but the same picture


@pytest.mark.parametrize("kwargs, message", [
    (dict(path="m.avi"), r"path: expected a \.mp4 or \.gif file"),
    (dict(fps=0), r"fps: must be > 0"),
])
def test_write_video_bad_arguments(frames, tmp_path, kwargs, message):
    path = tmp_path / kwargs.pop("path", "m.gif")
    with pytest.raises(ValueError, match=message):
        lie_opt.render.write_video(frames, path, **kwargs)


def test_hand_built_model_is_refused(newton_solution, lift):
    bare = lift.dynamics.model.replace(source=None)
    problem = lie_opt.MinEffortProblem(bare, lift.start[0], lift.goal[0], 1.0)
    r = dataclasses.replace(newton_solution, problem=problem)
    with pytest.raises(ValueError, match=r"^result: its model was built by hand"):
        lie_opt.render.render_frames(r, num_frames=2)
