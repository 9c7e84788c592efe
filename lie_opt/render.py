"""Rendered motions through MuJoCo's offscreen renderer (headless: set ``MUJOCO_GL=egl`` or
``osmesa`` before mujoco is imported).

    lie_opt.render.render(result, "motion.mp4")       # or .gif; optimum solid, initial guess ghost
    lie_opt.render.render_frames(result, num_frames=60, width=640, height=480) -> (F, H, W, 3)
    lie_opt.render.write_video(frames, path, fps)
"""

from lie_opt._src.render import render as render
from lie_opt._src.render import render_frames as render_frames
from lie_opt._src.render import write_video as write_video

__all__ = ["render", "render_frames", "write_video"]
