"""Figures and animations of solved movements (matplotlib figures, no pyplot state: the
user's backend is left alone).

    trajectory_figure(result)          joint values and actuator torques over time
    convergence_figure({name: result}) gradient norm and cost - best cost per iteration, log
                                       scale (the paper's Fig. 3)
    motion_figure(result)              film strip of stick figures, initial guess over optimum
                                       (the paper's Fig. 5 for the rower)
    animate(result, "motion.gif")      the same as a GIF (pillow writer)

The mechanism is drawn as a stick figure from :func:`lie_opt.body_poses`: a line from each body
frame's origin to each child body's origin, closure segments from a loop's two bodies to the
point where the loop is cut, and each leaf link continued as a uniform rod symmetric about its
centre of mass (exact for the case studies' rods). Bodies fixed to the world are drawn as ground
marks. Planar mechanisms moving in the world x-z plane are drawn in that plane, any other in 3D.

Every function takes a :class:`lie_opt.optimize.Result` (``i`` picks a member of a batch) and
samples it as ``Result.sample`` does, in one jitted call; call them outside jit.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
from matplotlib import animation as _animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import lie
from .dynamics import body_poses
from .model import Model
from .solvers import _comparison_params

__all__ = [
    "trajectory_figure",
    "convergence_figure",
    "motion_figure",
    "animate",
    "save",
    "stick_figure_points",
    "Skeleton",
    "skeleton",
]

def _new_figure(size: tuple[float, float]) -> Figure:
    """A figure outside pyplot (no global state, no window), drawn by the Agg canvas."""
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


_OPT = dict(color="tab:blue", lw=2.2, alpha=1.0)
_INIT = dict(color="0.55", lw=1.4, alpha=0.8, ls="--")


# ----------------------------------------------------------------------------- results
_poses = jax.jit(jax.vmap(body_poses, in_axes=(None, 0)))


# ----------------------------------------------------------------------------- time plots
def trajectory_figure(
    result, *, num: int = 201, initial=True, i: int | None = None, title: str | None = None
) -> Figure:
    """Joint values (top) and actuator torques (bottom) against time.

    Args:
      result: a solve's Result (``i`` picks a batch member).
      num: time samples over [0, T].
      initial: also draw the initial guess, dashed: True (the problem's straight line), False,
        or params (P,) of any other motion of the same problem.
    """
    r = result.member(i)
    T = r.duration()
    t = np.linspace(0.0, T, num)
    opt = r.problem.sample(r.params, t)
    theta0 = _comparison_params(r, initial)
    ini = None if theta0 is None else r.problem.sample(theta0, t, hold=True)

    qnames = r.problem.dynamics.coordinate_names
    tnames = r.problem.dynamics.torque_names
    ax_q, ax_t = _new_figure((8, 6.5)).subplots(2, 1, sharex=True)
    fig = ax_q.figure
    colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, key, names in ((ax_q, "q", qnames), (ax_t, "tau", tnames)):
        for j, name in enumerate(names):
            c = colors[j % len(colors)]
            ax.plot(t, opt[key][:, j], color=c, lw=1.8, label=name)
            if ini is not None:
                ax.plot(t, ini[key][:, j], color=c, lw=1.0, ls="--", alpha=0.7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=min(4, len(names)), loc="best")
    ax_q.set_ylabel("joint value (rad, or m if prismatic)")
    ax_t.set_ylabel("torque (N m, or N)")
    ax_t.set_xlabel("time (s)")
    if title is None:
        title = f"optimum: cost {float(r.cost):.6g}"
        if ini is not None:
            title += "   (dashed: initial guess)"
    ax_q.set_title(title, fontsize=10)
    return fig


def convergence_figure(
    results: Mapping[str, object], *, best_cost: float | None = None, title: str | None = None
) -> Figure:
    """Gradient norm and cost minus the best cost against iteration, log scale (paper Fig. 3).

    Args:
      results: method name -> Result (single problems, not batches).
      best_cost: the reference J*; default the lowest cost any of the histories reached. Points
        at or below it (the best run's last iterate, say) cannot be shown on a log scale and are
        left out.
    """
    if not results:
        raise ValueError("results: need at least one Result")
    hist = {}
    for name, r in results.items():
        if np.ndim(r.cost) != 0:
            raise ValueError(f"results[{name!r}]: a batch; pass single solves")
        h = {k: np.asarray(v) for k, v in r.history._asdict().items()}
        last = int(r.iterations)
        hist[name] = {k: v[: last + 1] for k, v in h.items()}
    if best_cost is None:
        best_cost = min(float(np.nanmin(h["cost"])) for h in hist.values())
    ax_g, ax_c = _new_figure((11, 4.2)).subplots(1, 2)
    fig = ax_g.figure
    for name, h in hist.items():
        it = np.arange(h["cost"].shape[0])
        gn = np.where(h["grad_norm"] > 0, h["grad_norm"], np.nan)
        dc = h["cost"] - best_cost
        dc = np.where(dc > 0, dc, np.nan)
        ax_g.semilogy(it, gn, marker=".", ms=4, lw=1.3, label=name)
        ax_c.semilogy(it, dc, marker=".", ms=4, lw=1.3, label=name)
    ax_g.set_ylabel("|grad J|")
    ax_c.set_ylabel(f"J - J*   (J* = {best_cost:.10g})")
    for ax in (ax_g, ax_c):
        ax.set_xlabel("iteration")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=9)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


# ----------------------------------------------------------------------------- stick figures
@dataclasses.dataclass(frozen=True)
class Skeleton:
    """How to draw a model as sticks, from its body tree (static, numpy).

    bones: (parent body, child body) pairs, both moving (not the world's fixed bodies).
    grounded: moving bodies whose parent body is fixed to the world (drawn with a ground mark).
    closures: (body, link, point (3,) in that link's frame) for each side of each loop: a stick
      from the body's origin to the cut point.
    rods: (body, link, tip (3,) in the link frame) for leaf links: a stick to the far end of a
      uniform rod symmetric about the link's centre of mass.
    """

    bones: tuple[tuple[int, int], ...]
    grounded: tuple[int, ...]
    closures: tuple[tuple[int, int, np.ndarray], ...]
    rods: tuple[tuple[int, int, np.ndarray], ...]


def skeleton(model: Model) -> Skeleton:
    """Derive a :class:`Skeleton` from ``model.body_link`` and the link tree.

    The Model keeps, per source body, only the link carrying it; a body's parent is taken to be
    the first body (in source order) on the nearest ancestor link that carries one, or, for a body
    merged into its link without a joint, the first body on that same link.
    """
    nb = len(model.body_names)
    first: dict[int, int] = {}  # link -> the first body it carries (the one its joint moves)
    for b, L in enumerate(model.body_link):
        first.setdefault(L, b)
    parent = [-1] * nb
    for b, L in enumerate(model.body_link):
        if first[L] != b:
            parent[b] = first[L]
            continue
        if L < 0:
            continue  # the world itself
        p = model.parents[L]
        while p >= 0 and p not in first:
            p = model.parents[p]
        parent[b] = first.get(p, -1)

    def fixed(b):
        return b < 0 or model.body_link[b] < 0

    bones = tuple((parent[b], b) for b in range(nb) if not fixed(b) and not fixed(parent[b]))
    grounded = tuple(b for b in range(nb) if not fixed(b) and fixed(parent[b]))

    closures, attach = [], {L: [np.zeros(3)] for L in range(model.n)}
    for loop in model.loops:
        for L, F in ((loop.link_a, loop.frame_a), (loop.link_b, loop.frame_b)):
            if L < 0 or L not in first:
                continue
            p = np.asarray(F)[:3, 3]
            closures.append((first[L], L, p))
            attach[L].append(p)

    parents_of_bones = {model.body_link[pb] for (pb, _) in bones}
    rods = []
    for L, b in first.items():
        if L < 0 or L in parents_of_bones:
            continue  # the world, or not a leaf link
        G = np.asarray(model.inertias[L])
        m = G[3, 3]
        if m <= 0:
            continue  # massless: no centre of mass to mirror about
        com = np.asarray(lie.vee(G[:3, 3:] / m))  # G = [[I, m [r]], [m [r]^T, m 1]]: r = the centre of mass
        if min(np.linalg.norm(com - a) for a in attach[L]) <= 1e-6:
            continue  # mass centred on a joint or cut point: nothing to extend
        far = max(attach[L], key=lambda a: np.linalg.norm(a - com))
        tip = 2.0 * com - far
        if min(np.linalg.norm(tip - a) for a in attach[L]) > 1e-6:
            rods.append((b, L, tip))
    return Skeleton(bones, grounded, tuple(closures), tuple(rods))


def stick_figure_points(model: Model, q_all, skel: Skeleton | None = None):
    """World coordinates of the sticks for each frame.

    Args:
      q_all: (F, n) values of every joint (``Result.sample(t)["q_all"]``).

    Returns:
      segments (F, S, 2, 3); joints (F, J, 3), the moving bodies' origins; ground (G, 3), where
      bodies are hinged to the world; rails (R, 2, 3), the stretch of each slide on the world
      that the motion uses.
    """
    skel = skeleton(model) if skel is None else skel
    Q = jnp.asarray(q_all)
    if Q.ndim != 2 or Q.shape[1] != model.n:
        raise ValueError(f"q_all: expected shape (F, {model.n}), got {Q.shape}")
    F = Q.shape[0]
    pad = -(-max(F, 1) // 256) * 256 - F  # one compiled program for every frame count
    last = Q[-1:] if F else jnp.zeros((1, model.n), Q.dtype)
    Qp = jnp.concatenate([Q, jnp.broadcast_to(last, (pad, model.n))])
    B = np.asarray(_poses(model, Qp))[:F]  # (F, nbody, 4, 4)
    O = B[:, :, :3, 3]
    segs = [np.stack([O[:, a], O[:, b]], axis=1) for a, b in skel.bones]
    for b, L, p in skel.closures + skel.rods:
        # The point in link L's frame; body b is L's first body, whose offset maps to L's frame.
        T_link = B[:, b] @ np.linalg.inv(np.asarray(model.body_offset[b]))
        w = T_link[:, :3, :3] @ p + T_link[:, :3, 3]
        segs.append(np.stack([O[:, b], w], axis=1))
    segments = np.stack(segs, axis=1) if segs else np.zeros((Q.shape[0], 0, 2, 3))
    moving = [b for b in range(len(model.body_names)) if model.body_link[b] >= 0]
    # Grounded bodies: a fixed origin (a hinge on the world) gets a ground mark; one that moves
    # (a slide on the world) gets its rail, the segment its origin sweeps.
    ground, rails = [], []
    for b in skel.grounded:
        o = O[:, b]
        if float(np.max(np.linalg.norm(o - o[0], axis=-1))) <= 1e-9:
            ground.append(o[0])
        else:
            d = o[np.argmax(np.linalg.norm(o - o[0], axis=-1))] - o[0]  # along the rail
            d = d / np.linalg.norm(d)
            s = (o - o[0]) @ d
            rails.append(np.stack([o[0] + s.min() * d, o[0] + s.max() * d]))
    return (segments, O[:, moving], np.array(ground).reshape(-1, 3),
            np.array(rails).reshape(-1, 2, 3))


def _planar_xz(points: np.ndarray) -> bool:
    y = points[..., 1]
    scale = max(1.0, float(np.max(np.abs(points))))
    return float(np.max(y) - np.min(y)) <= 1e-9 * scale


def _frames(result, num_frames, initial):
    T = result.duration()
    t = np.linspace(0.0, T, num_frames)
    model = result.problem.dynamics.model
    skel = skeleton(model)
    opt = stick_figure_points(model, result.problem.sample(result.params, t)["q_all"], skel)
    theta0 = _comparison_params(result, initial)
    ini = None
    if theta0 is not None:
        ini = stick_figure_points(model, result.problem.sample(theta0, t, hold=True)["q_all"], skel)
    return t, opt, ini


class _Canvas:
    """Axes (2D x-z or 3D) with fixed limits and artists that are updated frame by frame."""

    def __init__(self, ax, projection, pts, compact=False):
        self.ax, self.proj = ax, projection
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.12 + 1e-3
        if projection == "xz":
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[2] - r, c[2] + r)
            ax.set_aspect("equal")
            ax.grid(True, alpha=0.3)
            if compact:
                ax.tick_params(labelbottom=False, labelleft=False)
            else:
                ax.set_xlabel("x (m)")
                ax.set_ylabel("z (m)")
        else:
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=22, azim=-60)
            if compact:
                ax.set_xticklabels([])
                ax.set_yticklabels([])
                ax.set_zticklabels([])
            else:
                ax.set_xlabel("x (m)")
                ax.set_ylabel("y (m)")
                ax.set_zlabel("z (m)")

    def sticks(self, segments, joints, style, label=None):
        """Draw one frame: a line per stick and a dot per moving body origin."""
        lines = []
        for s, seg in enumerate(segments):
            (line,) = self.ax.plot(*self._split(seg), solid_capstyle="round",
                                   label=label if s == 0 else None, **style)
            lines.append(line)
        (dots,) = self.ax.plot(*self._split(joints), ls="none", marker="o", ms=4,
                               color=style["color"], alpha=style["alpha"])
        return lines, dots

    def _split(self, p):
        p = np.asarray(p)
        return (p[:, 0], p[:, 2]) if self.proj == "xz" else (p[:, 0], p[:, 1], p[:, 2])

    def update(self, artists, segments, joints):
        lines, dots = artists
        for line, seg in zip(lines, segments):
            if self.proj == "xz":
                line.set_data(seg[:, 0], seg[:, 2])
            else:
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
        if self.proj == "xz":
            dots.set_data(joints[:, 0], joints[:, 2])
        else:
            dots.set_data_3d(joints[:, 0], joints[:, 1], joints[:, 2])

    def ground(self, pts, rails):
        if len(pts):
            self.ax.plot(*self._split(pts), ls="none", marker="^", ms=10, color="k", zorder=0)
        for rail in rails:
            self.ax.plot(*self._split(rail), color="k", lw=4, alpha=0.35, zorder=0)


def _figure(projection, pts, title):
    fig = _new_figure((6, 6))
    ax = fig.add_subplot(111, projection=None if projection == "xz" else "3d")
    if title:
        ax.set_title(title, fontsize=10)
    return fig, _Canvas(ax, projection, pts)


def _projection(projection, opt, ini):
    pts = [opt[0].reshape(-1, 3), opt[1].reshape(-1, 3), opt[2], opt[3].reshape(-1, 3)]
    if ini is not None:
        pts += [ini[0].reshape(-1, 3), ini[1].reshape(-1, 3), ini[3].reshape(-1, 3)]
    pts = np.concatenate(pts)
    if projection == "auto":
        projection = "xz" if _planar_xz(pts) else "3d"
    if projection not in ("xz", "3d"):
        raise ValueError(f"projection: expected 'auto', 'xz' or '3d', got {projection!r}")
    return projection, pts


def motion_figure(
    result, *, num: int = 6, initial=True, i: int | None = None, projection: str = "auto",
    title: str | None = None,
) -> Figure:
    """Film strip of stick figures at ``num`` evenly spaced times: the initial guess (grey,
    top row) and the optimum (blue, bottom row), on common axes — before/after, like the paper's
    Fig. 5 for the rower."""
    r = result.member(i)
    t, opt, ini = _frames(r, num, initial)
    projection, pts = _projection(projection, opt, ini)
    rows = [("optimum", opt, _OPT)] if ini is None else [("initial guess", ini, _INIT),
                                                          ("optimum", opt, _OPT)]
    fig = _new_figure((2.3 * num, 2.5 * len(rows) + 0.4))
    for row, (label, data, style) in enumerate(rows):
        for k in range(num):
            ax = fig.add_subplot(len(rows), num, row * num + k + 1,
                                 projection=None if projection == "xz" else "3d")
            cv = _Canvas(ax, projection, pts, compact=True)
            cv.ground(data[2], data[3])
            cv.sticks(data[0][k], data[1][k], style)
            if row == 0:
                ax.set_title(f"t = {t[k]:.2f} s", fontsize=9)
            if k == 0:
                (ax.set_zlabel if projection == "3d" else ax.set_ylabel)(label, fontsize=10)
    fig.suptitle(title or "initial guess (top) and optimum (bottom)", fontsize=11)
    return fig


def animate(
    result, path, *, num_frames: int | None = None, fps: float | None = None, initial=True,
    i: int | None = None, projection: str = "auto", title: str | None = None, dpi: int = 80,
) -> str:
    """Write a GIF of the mechanism's motion (pillow writer) and return its path.

    Args:
      num_frames: default one per 0.04 s of motion (and one more), at least 30, at most 150.
      fps: default real time (num_frames / T), at most 50 (GIF frame delays are in 10 ms).
      initial: overlay the initial guess (True), or not (False), or params of another motion.
      projection: "auto" (x-z plane if the motion stays in it, else 3D), "xz" or "3d".
    """
    r = result.member(i)
    T = r.duration()
    if num_frames is None:
        num_frames = int(np.clip(round(T / 0.04) + 1, 30, 150))
    if fps is None:
        fps = min(50.0, (num_frames - 1) / T)
    t, opt, ini = _frames(r, num_frames, initial)
    projection, pts = _projection(projection, opt, ini)
    fig, cv = _figure(projection, pts, title)
    cv.ground(opt[2], opt[3])
    art_ini = None
    if ini is not None:
        art_ini = cv.sticks(ini[0][0], ini[1][0], _INIT, label="initial guess")
    art_opt = cv.sticks(opt[0][0], opt[1][0], _OPT, label="optimum")
    text = cv.ax.text2D if projection == "3d" else cv.ax.text
    clock = text(0.02, 0.95, "", transform=cv.ax.transAxes)
    cv.ax.legend(loc="upper right", fontsize=9)

    fig.canvas.draw()
    fig.set_layout_engine("none")  # lay out once: constrained layout on every frame costs 3x

    path = str(path)
    writer = _animation.PillowWriter(fps=fps)
    with writer.saving(fig, path, dpi):
        for k in range(num_frames):
            if art_ini is not None:
                cv.update(art_ini, ini[0][k], ini[1][k])
            cv.update(art_opt, opt[0][k], opt[1][k])
            clock.set_text(f"t = {t[k]:.2f} s")
            writer.grab_frame()
    return path


def save(fig: Figure, path, dpi: int = 120) -> str:
    """Save a figure to ``path`` and return the path."""
    path = str(path)
    fig.savefig(path, dpi=dpi)
    return path
