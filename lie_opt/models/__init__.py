"""The paper's mechanisms as MJCF files, their loaders, and the case studies.

    two_link()      planar 2-link arm (case study 1)
    closed_chain()  PHANToM-like parallelogram arm, exactly actuated (case study 2, Fig. 2)
    rower()         planar rower, redundantly actuated, 2 weld loops (case study 3, Figs. 4-5)
    panda()         the Franka Panda of example-robot-data (when installed)
    case_study(name) -> dict(model, start, goal, duration, num_control_points, closed_kwargs);
                    "panda" is a case too (a reach across 60 % of every joint's range)

so that ``MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
cs["num_control_points"], **cs["closed_kwargs"])`` is the case study (``closed_kwargs`` holds the
ClosedChainDynamics arguments and any other MinEffortProblem keywords the case needs, e.g. the
closed chain's ``joint_limits=True``). For closed chains start and
goal are the independent joints' positions (zero velocity and acceleration at both ends).
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .._src.mjcf import load_mjcf, load_urdf
from .._src.model import Model

__all__ = ["two_link", "closed_chain", "rower", "panda", "case_study", "CASE_STUDIES", "path",
           "keyframe"]

_DIR = Path(__file__).resolve().parent
CASE_STUDIES = ("two_link", "closed_chain", "rower")

# The rower's independent joints (the spline coordinates; rower.xml's suggestion) and its load.
ROWER_INDEPENDENT = ("knee", "hip", "lumbar", "shoulder", "elbow")
ROWER_OAR_TORQUE = -40.0  # N m on oar_pivot: 40 N m clockwise, resisting the drive (rower.xml)


def path(name: str) -> Path:
    """Path of a shipped MJCF file, e.g. ``path("rower")``."""
    p = _DIR / f"{name}.xml"
    if not p.is_file():
        raise ValueError(f"name: no shipped model {name!r} (have {CASE_STUDIES})")
    return p


def keyframe(name: str, key: str) -> np.ndarray:
    """qpos of keyframe ``key`` of the shipped model ``name`` (all joints, MuJoCo order)."""
    import mujoco

    mj = mujoco.MjModel.from_xml_path(str(path(name)))
    k = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_KEY, key)
    if k < 0:
        raise ValueError(f"key: model {name!r} has no keyframe {key!r}")
    return np.array(mj.key_qpos[k], dtype=np.float64)


def two_link() -> Model:
    """Two-link planar arm (uniform 1 m, 1 kg rods), both joints actuated."""
    return load_mjcf(path("two_link"))


def closed_chain() -> Model:
    """PHANToM-like arm: 5 joints (j1, j2, j4, j3, j5 in qpos order), 1 connect loop, joints
    j1-j3 actuated, 3 dof."""
    return load_mjcf(path("closed_chain"))


def rower() -> Model:
    """Planar rower: 11 joints, 7 actuated, 2 weld loops, 5 dof."""
    return load_mjcf(path("rower"))


def panda() -> Model:
    """The Franka Panda of example-robot-data (7 arm joints and 2 finger slides), i.e.
    ``lie_opt.robots.load("panda")``; the package must be installed (``pip install example-robot-data``)."""
    from .._src.robots import load

    return load("panda")


def case_study(name: str) -> dict:
    """The case study ``name`` (one of :data:`CASE_STUDIES`) as a dict with keys model, start,
    goal, duration, num_control_points, closed_kwargs (the ClosedChainDynamics arguments)."""
    if name == "two_link":
        return dict(model=two_link(), start=np.array([-np.pi / 2, 0.0]),
                    goal=np.array([np.pi / 2, 0.0]), duration=1.0, num_control_points=9,
                    closed_kwargs={})
    if name == "closed_chain":
        m = closed_chain()
        idx = list(m.actuated)  # (j1, j2, j3) = qpos 0, 1, 3
        # Workspace limits on the independent joints (soft, via joint_limits=True): without them
        # the minimum-effort motion swings the upper arm down through j2 ~ -3 rad and drives the
        # parallelogram into its actuator singularity |j3 - j2| = pi/2, where J_p is singular.
        # |j2|, |j3| <= 0.7 keeps |j3 - j2| <= 1.4 rad (PHANToM-like ranges).
        rng = np.tile([-np.inf, np.inf], (m.n, 1))
        rng[m.joint_index("j1_base")] = (-1.0, 1.0)
        rng[m.joint_index("j2_upper_arm")] = (-0.7, 0.7)
        rng[m.joint_index("j3_crank")] = (-0.7, 0.7)
        m = m.replace(joint_range=jnp.asarray(rng))
        return dict(model=m, start=keyframe("closed_chain", "start")[idx],
                    goal=keyframe("closed_chain", "goal")[idx], duration=1.0,
                    num_control_points=9, closed_kwargs=dict(joint_limits=True))
    if name == "rower":
        m = rower()
        idx = [m.joint_index(j) for j in ROWER_INDEPENDENT]
        # Duration: the paper's is lost; 1 s, a relaxed drive (catch to finish).
        return dict(model=m, start=keyframe("rower", "catch")[idx],
                    goal=keyframe("rower", "finish")[idx], duration=1.0, num_control_points=10,
                    closed_kwargs=dict(independent=ROWER_INDEPENDENT,
                                       applied_torques={"oar_pivot": ROWER_OAR_TORQUE}))
    if name == "panda":
        m = panda()
        rng = np.asarray(m.joint_range)
        mid, half = rng.mean(1), 0.5 * (rng[:, 1] - rng[:, 0])
        # A reach across 60 % of every joint's range in 1.5 s, inside the (soft) joint limits.
        return dict(model=m, start=mid - 0.3 * half, goal=mid + 0.3 * half, duration=1.5,
                    num_control_points=8, closed_kwargs=dict(joint_limits=True))
    raise ValueError(f"name: unknown case study {name!r}; have {CASE_STUDIES + ('panda',)}")
