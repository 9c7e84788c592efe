"""Rendered motions: MuJoCo's offscreen renderer on the model's own bodies and geoms
(``Model.source``), the optimum drawn solid and the initial guess overlaid as a translucent
ghost, from a camera that frames the whole motion; written as MP4 (PyAV) or GIF (Pillow).

Headless machines need an OpenGL backend: ``MUJOCO_GL=egl`` (GPU or Mesa) or ``osmesa``; the
backend is MuJoCo's choice unless that variable is set (set it before ``import mujoco``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .mjcf import result_mjmodel
from .solvers import Result, _comparison_params

__all__ = ["render_frames", "write_video", "render"]

_GHOST_RGBA = (0.45, 0.47, 0.5, 0.35)  # the initial guess: translucent grey


def _camera(mujoco, mj, datas, qs, fovy: float):
    """A free camera on the centre of the motion's bounding box, looking along the direction of
    least spread (perpendicular to a planar motion's plane; from above), at the distance where
    the sphere around every geom (centre plus bounding radius) over every frame fills the view."""
    centres, reach = [], []
    for d, q in zip(datas, qs):
        for qk in q:
            d.qpos[:] = qk
            mujoco.mj_kinematics(mj, d)
            centres.append(np.concatenate([d.xpos[1:], d.geom_xpos]))
            reach.append(np.concatenate([np.zeros(mj.nbody - 1), mj.geom_rbound]))
    pts, reach = np.concatenate(centres), np.concatenate(reach)
    centre = 0.5 * ((pts - reach[:, None]).min(0) + (pts + reach[:, None]).max(0))
    _, _, Vt = np.linalg.svd(pts - pts.mean(0), full_matrices=False)
    view = Vt[-1] if Vt[-1][2] <= 0 else -Vt[-1]  # the direction of least spread, looking down
    if view[2] < -0.9:  # a motion in a horizontal plane: look at it obliquely
        view = np.array([0.0, 0.6, -0.8])
    radius = 1.05 * float(np.max(np.linalg.norm(pts - centre, axis=1) + reach))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre
    cam.distance = radius / np.tan(np.radians(fovy) / 2)
    cam.azimuth = float(np.degrees(np.arctan2(view[1], view[0])))
    cam.elevation = float(np.clip(np.degrees(np.arcsin(view[2])) - 15.0, -75.0, 0.0))
    return cam


def render_frames(
    result: Result, *, num_frames: int = 60, width: int = 640, height: int = 480,
    initial=True, i: int | None = None,
) -> np.ndarray:
    """(num_frames, height, width, 3) uint8 images of the motion at evenly spaced times.

    Args:
      result: a solve's :class:`~lie_opt.Result` (``i`` picks a batch member).
      initial: the ghost: True (the problem's straight-line guess), False, or params.
    """
    import mujoco

    r = result.member(i)
    if num_frames < 1 or width < 16 or height < 16:
        raise ValueError(f"num_frames, width, height: expected >= 1, 16, 16, got "
                         f"{num_frames}, {width}, {height}")
    mj = result_mjmodel(r, "rendering")
    mj.vis.global_.offwidth = max(int(mj.vis.global_.offwidth), width)
    mj.vis.global_.offheight = max(int(mj.vis.global_.offheight), height)
    t = np.linspace(0.0, r.duration(), num_frames)
    qs = [np.asarray(r.problem.sample(r.params, t)["q_all"], np.float64)]
    theta0 = _comparison_params(r, initial)
    if theta0 is not None:
        qs.append(np.asarray(r.problem.sample(theta0, t, hold=True)["q_all"], np.float64))
    datas = [mujoco.MjData(mj) for _ in qs]
    cam = _camera(mujoco, mj, datas, qs, float(mj.vis.global_.fovy))
    option = mujoco.MjvOption()
    far = 0.999 * float(mj.vis.map.zfar * mj.stat.extent)
    backdrop = np.linspace([236, 240, 245], [196, 202, 212], height).astype(np.uint8)[:, None, :]
    frames = np.empty((num_frames, height, width, 3), np.uint8)
    with mujoco.Renderer(mj, height, width) as renderer:
        for k in range(num_frames):
            for d, q in zip(datas, qs):
                d.qpos[:] = q[k]
                mujoco.mj_forward(mj, d)
            renderer.update_scene(datas[0], camera=cam, scene_option=option)
            if len(datas) > 1:
                scene, first = renderer.scene, renderer.scene.ngeom
                mujoco.mjv_addGeoms(mj, datas[1], option, mujoco.MjvPerturb(),
                                    mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
                for g in range(first, scene.ngeom):
                    scene.geoms[g].rgba[:] = _GHOST_RGBA
            rgb = renderer.render()
            renderer.enable_depth_rendering()
            empty = renderer.render() >= far  # nothing drawn: paint the backdrop
            renderer.disable_depth_rendering()
            frames[k] = np.where(empty[..., None], backdrop, rgb)
    return frames


def write_video(frames: np.ndarray, path: str | os.PathLike, fps: float = 30.0) -> str:
    """Write (F, H, W, 3) uint8 frames to ``path``: ``.mp4`` (H.264 through PyAV, ``pip install
    av``) or ``.gif`` (Pillow). Returns the path."""
    path = Path(path)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames: expected (F, H, W, 3) uint8 with F >= 1, got {frames.shape} {frames.dtype}")
    if not fps > 0:
        raise ValueError(f"fps: must be > 0, got {fps}")
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    elif suffix == ".mp4":
        try:
            import av
        except ImportError:
            raise ValueError("path: writing MP4 needs PyAV (pip install av, or lie_opt[render])") from None
        h, w = frames.shape[1] // 2 * 2, frames.shape[2] // 2 * 2  # H.264 wants even sizes
        with av.open(str(path), mode="w") as container:
            stream = container.add_stream("libx264", rate=int(round(fps)))
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
            for f in frames:
                for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f[:h, :w]), format="rgb24")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
    else:
        raise ValueError(f"path: expected a .mp4 or .gif file, got {str(path)!r}")
    return str(path)


def render(
    result: Result, path: str | os.PathLike, *, fps: float = 30.0, num_frames: int | None = None,
    width: int = 640, height: int = 480, initial=True, i: int | None = None,
) -> str:
    """Render the motion (:func:`render_frames`, real time at ``fps`` unless ``num_frames`` is
    given) and write it to ``path`` (.mp4 or .gif). Returns the path."""
    if num_frames is None:
        num_frames = max(2, int(round(result.member(i).duration() * fps)) + 1)
    frames = render_frames(result, num_frames=num_frames, width=width, height=height,
                           initial=initial, i=i)
    return write_video(frames, path, fps)
