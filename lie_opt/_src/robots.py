"""A registry of robot descriptions available offline: lie_opt's own MJCF case studies and the
arms of installed description packages (example-robot-data's URDFs).

Each entry names the package that ships it, the file inside that package's data folder and the
loader options it needs (e.g. ``ignore_friction`` for URDFs that declare joint friction, which
the loader refuses by default). Nothing is downloaded: a robot whose package is missing is
listed by :func:`robot_names` with ``installed=False`` and :func:`load` says what to install.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import warnings
from pathlib import Path

from .mjcf import load_mjcf, load_urdf
from .model import Model

__all__ = ["Robot", "ROBOTS", "robot_names", "robot_path", "load"]

_ERD = "example-robot-data"
_ERD_ROOT = "cmeel.prefix/share/example-robot-data/robots"


@dataclasses.dataclass(frozen=True)
class Robot:
    """One registry entry: ``file`` is relative to ``package``'s robot folder."""

    name: str
    package: str
    file: str
    description: str
    options: tuple[tuple[str, object], ...] = ()

    @property
    def format(self) -> str:
        return "mjcf" if self.file.endswith(".xml") else "urdf"


def _erd(name: str, file: str, description: str, **options) -> Robot:
    return Robot(name, _ERD, file, description, tuple(sorted(options.items())))


ROBOTS: dict[str, Robot] = {r.name: r for r in (
    Robot("two_link", "lie_opt", "two_link.xml", "planar two-link arm (case study 1)"),
    Robot("closed_chain", "lie_opt", "closed_chain.xml", "PHANToM-like closed-chain arm, 5 joints, 3 dof (case study 2)"),
    Robot("rower", "lie_opt", "rower.xml", "planar rower, 11 joints, 5 dof, redundantly actuated (case study 3)"),
    _erd("panda", "panda_description/urdf/panda.urdf", "Franka Emika Panda: 7 revolute joints and 2 finger slides"),
    _erd("ur3", "ur_description/urdf/ur3_robot.urdf", "Universal Robots UR3, 6 revolute joints"),
    _erd("ur5", "ur_description/urdf/ur5_robot.urdf", "Universal Robots UR5, 6 revolute joints"),
    _erd("ur10", "ur_description/urdf/ur10_robot.urdf", "Universal Robots UR10, 6 revolute joints"),
    _erd("kinova", "kinova_description/robots/kinova.urdf", "Kinova Jaco 2 (j2s6s200), 6 revolute joints"),
    _erd("xarm7", "xarm_description/urdf/xarm7.urdf", "UFACTORY xArm 7, 7 revolute joints", ignore_friction=True),
    _erd("z1", "z1_description/urdf/z1.urdf", "Unitree Z1, 6 revolute joints and a gripper", ignore_friction=True),
    _erd("so100", "so_arm_description/urdf/so100.urdf", "SO-ARM100, 5 revolute joints and a gripper"),
    _erd("so101", "so_arm_description/urdf/so101.urdf", "SO-ARM101, 5 revolute joints and a gripper"),
    _erd("talos_left_arm", "talos_data/robots/talos_left_arm.urdf", "PAL TALOS left arm, 7 revolute joints",
         ignore_friction=True),
    _erd("baxter", "baxter_description/urdf/baxter.urdf", "Rethink Baxter: a tree of two 7-joint arms, head and grippers"),
    _erd("double_pendulum", "double_pendulum_description/urdf/double_pendulum.urdf", "double pendulum, 2 revolute joints"),
)}


def _package_root(package: str) -> Path | None:
    """The folder holding ``package``'s robot files, or None if it is not installed."""
    if package == "lie_opt":
        return Path(__file__).resolve().parent.parent / "models"
    try:
        dist = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        return None
    root = Path(dist.locate_file(_ERD_ROOT))
    return root if root.is_dir() else None


def _entry(name: str) -> Robot:
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"name: unknown robot {name!r}; the registry has {tuple(ROBOTS)}") from None


def robot_path(name: str) -> Path:
    """The description file of robot ``name``; ValueError naming the package if not installed."""
    r = _entry(name)
    root = _package_root(r.package)
    path = root / r.file if root is not None else None
    if path is None or not path.is_file():
        raise ValueError(f"name: robot {name!r} needs the package {r.package!r}, which is not installed "
                         f"(pip install {r.package})" if root is None else
                         f"name: robot {name!r}: {r.file} is missing from {root}")
    return path


def robot_names(installed: bool = True) -> tuple[str, ...]:
    """Names of the registry's robots: those whose files are on this machine (``installed=True``)
    or every entry."""
    def present(r: Robot) -> bool:
        root = _package_root(r.package)
        return root is not None and (root / r.file).is_file()

    return tuple(name for name, r in ROBOTS.items() if not installed or present(r))


def load(name: str, **kwargs) -> Model:
    """Load robot ``name`` with its registry options (overridable by ``kwargs``, passed on to
    :func:`lie_opt.load_urdf` or :func:`lie_opt.load_mjcf`).

    Warnings about visual meshes MuJoCo cannot read (dynamics uses only the inertials) are
    silenced; every other loader warning (mimic couplings, friction set aside, inertias taken
    from the URDF) is shown.
    """
    r = _entry(name)
    path = robot_path(name)
    options = dict(r.options, **kwargs)
    if r.format == "mjcf":
        return load_mjcf(path, **options)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="load_urdf: dropped")
        return load_urdf(path, **options)
