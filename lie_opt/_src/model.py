"""The kinematic and inertial model: a frozen pytree built once, outside jit.

Topology (parents, joint kinds, names, which joints are actuated, loop-closure bodies) is static
metadata; numbers (screws, home frames, inertias, gravity, closure frames) are array leaves.

Link i is moved by joint i; its frame relative to its parent link is (paper eq. [21])

    T_parent_i(q_i) = M_i exp([S_i] q_i),

with M_i = ``home[i]`` and S_i = ``screws[i]`` the joint screw in frame i (revolute: (a, p x a)
for a unit axis a through the point p; prismatic: (0, a)). Parent index -1 is the world.
"""

from __future__ import annotations

from typing import Literal, Sequence

import jax.numpy as jnp
import numpy as np
from jax import Array

from .pytree import device_array, pytree_dataclass, replace, static_field
from .tree import WALKS

JointKind = Literal["revolute", "prismatic"]
JOINT_KINDS: tuple[str, ...] = ("revolute", "prismatic")

__all__ = ["Model", "LoopClosure", "MujocoSource", "JOINT_KINDS"]


class MujocoSource:
    """The compiled MuJoCo model a :class:`Model` was read from, kept as MuJoCo's binary (MJB)
    so that rendering and simulation see the same bodies, geoms and joints.

    Hashable by content (a static field of the model: two models from the same file share jit
    caches); :meth:`mjmodel` rebuilds a fresh ``mujoco.MjModel``.
    """

    __slots__ = ("mjb", "_digest")

    def __init__(self, mjb: bytes):
        import hashlib

        self.mjb = bytes(mjb)
        self._digest = hashlib.sha256(self.mjb).digest()

    @classmethod
    def from_mjmodel(cls, mj) -> "MujocoSource":
        import mujoco

        buf = np.zeros(mujoco.mj_sizeModel(mj), np.uint8)
        mujoco.mj_saveModel(mj, None, buf)
        return cls(buf.tobytes())

    def mjmodel(self):
        """A new ``mujoco.MjModel`` compiled from the stored binary."""
        import os
        import tempfile

        import mujoco

        fd, path = tempfile.mkstemp(suffix=".mjb")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(self.mjb)
            return mujoco.MjModel.from_binary_path(path)
        finally:
            os.unlink(path)

    def __getstate__(self):
        return self.mjb

    def __setstate__(self, mjb):
        MujocoSource.__init__(self, mjb)

    def __hash__(self) -> int:
        return hash(self._digest)

    def __eq__(self, other) -> bool:
        return isinstance(other, MujocoSource) and other._digest == self._digest

    def __repr__(self) -> str:
        return f"MujocoSource({len(self.mjb)} bytes)"


@pytree_dataclass
class LoopClosure:
    """A cut of a closed chain: frame A on ``link_a`` must coincide with frame B on ``link_b``.

    ``kind`` is "connect" (positions coincide: 3 rows) or "weld" (whole frames coincide: 6 rows).
    ``frame_a`` = T_linka_A and ``frame_b`` = T_linkb_B are fixed (4, 4) offsets; a link index of
    -1 is the world. The residual is log(T_world_A^-1 T_world_B) for a weld and the position of B
    in frame A for a connect (docs/closed_chains.md §1).
    """

    link_a: int = static_field()
    link_b: int = static_field()
    kind: str = static_field()
    name: str = static_field()
    frame_a: Array
    frame_b: Array

    @property
    def rows(self) -> tuple[int, ...]:
        """Rows of the 6-vector residual this closure constrains (before rank selection)."""
        return (3, 4, 5) if self.kind == "connect" else (0, 1, 2, 3, 4, 5)


@pytree_dataclass
class Model:
    """A tree of links joined by 1-dof joints (plus optional loop closures).

    Shapes: n joints (= links); ``screws`` (n, 6), ``home`` (n, 4, 4), ``inertias`` (n, 6, 6)
    (the generalized inertia G_i of link i in frame i, eq. [20]), ``gravity`` (3,) in the world
    frame. ``body_link``/``body_offset`` map each source (e.g. MuJoCo) body to the link that carries
    it and its fixed frame there, so wrenches and closures can be given per body.
    ``tree_walk`` ("auto", "loop" or "scan", static) says how the recursions are traced: an
    unrolled loop (fast to run) or ``lax.scan`` over links (compile time independent of n: one
    scan per run of links each the child of the one before, up to 8 runs, else one over all
    links); "auto" unrolls up to 16 links.
    """

    parents: tuple[int, ...] = static_field()
    joint_kinds: tuple[str, ...] = static_field()
    joint_names: tuple[str, ...] = static_field()
    actuated: tuple[int, ...] = static_field()
    body_names: tuple[str, ...] = static_field()
    body_link: tuple[int, ...] = static_field()
    tree_walk: str = static_field()
    screws: Array
    home: Array
    inertias: Array
    gravity: Array
    body_offset: Array
    loops: tuple[LoopClosure, ...]
    armature: Array
    damping: Array
    stiffness: Array
    springref: Array
    joint_range: Array
    source: MujocoSource | None = static_field(default=None)

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        parents: Sequence[int],
        joint_kinds: Sequence[str],
        screws: np.ndarray,
        home: np.ndarray,
        inertias: np.ndarray,
        gravity: np.ndarray = (0.0, 0.0, -9.81),
        *,
        joint_names: Sequence[str] | None = None,
        actuated: Sequence[int] | None = None,
        body_names: Sequence[str] | None = None,
        body_link: Sequence[int] | None = None,
        body_offset: np.ndarray | None = None,
        loops: Sequence[LoopClosure] = (),
        armature: np.ndarray | None = None,
        damping: np.ndarray | None = None,
        stiffness: np.ndarray | None = None,
        springref: np.ndarray | None = None,
        joint_range: np.ndarray | None = None,
        tree_walk: str = "auto",
        source: MujocoSource | None = None,
    ) -> "Model":
        """Validate and freeze a model. Raises ValueError naming the offending argument.

        ``armature``, ``damping``, ``stiffness`` and ``springref`` (n,) are the joint-space terms
        MuJoCo adds to its inverse dynamics (tau += armature qdd + damping qd + stiffness
        (q - springref)); they default to zero. ``joint_range`` (n, 2) defaults to (-inf, inf)
        and is used only by the optimizer's joint-limit penalty. ``source`` is the MuJoCo model it
        was read from (rendering and simulation need it), None for a model built by hand.
        """
        if tree_walk not in WALKS:
            raise ValueError(f"tree_walk: expected one of {WALKS}, got {tree_walk!r}")
        parents = tuple(int(p) for p in parents)
        n = len(parents)
        if n == 0:
            raise ValueError("parents: a model needs at least one joint")
        for i, p in enumerate(parents):
            if not -1 <= p < i:
                raise ValueError(
                    f"parents[{i}] = {p}: links must be in topological order (parent < child)"
                )
        joint_kinds = tuple(str(k) for k in joint_kinds)
        if len(joint_kinds) != n:
            raise ValueError(f"joint_kinds: expected {n} entries, got {len(joint_kinds)}")
        for i, k in enumerate(joint_kinds):
            if k not in JOINT_KINDS:
                raise ValueError(
                    f"joint_kinds[{i}] = {k!r}: unknown joint type (supported: {JOINT_KINDS})"
                )
        screws = _finite_array("screws", screws, (n, 6))
        home = _finite_array("home", home, (n, 4, 4))
        inertias = _finite_array("inertias", inertias, (n, 6, 6))
        gravity = _finite_array("gravity", gravity, (3,))
        joint_names = tuple(joint_names) if joint_names is not None else tuple(
            f"joint{i}" for i in range(n)
        )
        if len(joint_names) != n:
            raise ValueError(f"joint_names: expected {n} names, got {len(joint_names)}")
        actuated = tuple(range(n)) if actuated is None else tuple(int(a) for a in actuated)
        if len(set(actuated)) != len(actuated) or any(not 0 <= a < n for a in actuated):
            raise ValueError(f"actuated: indices must be distinct joints in [0, {n}), got {actuated}")
        if body_names is None:
            body_names = tuple(f"link{i}" for i in range(n))
            body_link = tuple(range(n))
            body_offset = np.broadcast_to(np.eye(4), (n, 4, 4))
        body_names = tuple(body_names)
        body_link = tuple(int(b) for b in body_link)
        body_offset = _finite_array("body_offset", body_offset, (len(body_names), 4, 4))

        zeros = np.zeros(n)
        armature = _finite_array("armature", zeros if armature is None else armature, (n,))
        damping = _finite_array("damping", zeros if damping is None else damping, (n,))
        stiffness = _finite_array("stiffness", zeros if stiffness is None else stiffness, (n,))
        springref = _finite_array("springref", zeros if springref is None else springref, (n,))
        for name, a in (("armature", armature), ("damping", damping), ("stiffness", stiffness)):
            if np.any(a < 0):
                raise ValueError(f"{name}: must be non-negative, got {a}")
        if joint_range is None:
            joint_range = np.tile([-np.inf, np.inf], (n, 1))
        joint_range = np.asarray(joint_range, dtype=np.float64)
        if joint_range.shape != (n, 2) or np.any(np.isnan(joint_range)) or np.any(
            joint_range[:, 0] > joint_range[:, 1]
        ):
            raise ValueError(f"joint_range: expected (n, 2) = ({n}, 2) with low <= high")

        for i in range(n):
            _check_screw(i, joint_kinds[i], screws[i])
            _check_frame(f"home[{i}]", home[i])
            _check_inertia(i, joint_names[i], inertias[i])
        for loop in loops:
            if loop.kind not in ("connect", "weld"):
                raise ValueError(f"loops: closure {loop.name!r} has unknown kind {loop.kind!r}")
            for side, link in (("link_a", loop.link_a), ("link_b", loop.link_b)):
                if not -1 <= link < n:
                    raise ValueError(f"loops: closure {loop.name!r} {side} = {link} out of range")
            if loop.link_a == loop.link_b:
                raise ValueError(f"loops: closure {loop.name!r} joins link {loop.link_a} to itself")

        return cls(
            parents=parents,
            joint_kinds=joint_kinds,
            joint_names=joint_names,
            actuated=actuated,
            body_names=body_names,
            body_link=body_link,
            tree_walk=tree_walk,
            loops=tuple(loops),
            screws=device_array(screws),
            home=device_array(home),
            inertias=device_array(inertias),
            gravity=device_array(gravity),
            body_offset=device_array(body_offset),
            armature=device_array(armature),
            damping=device_array(damping),
            stiffness=device_array(stiffness),
            springref=device_array(springref),
            joint_range=device_array(joint_range),
            source=source,
        )

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of joints (= links)."""
        return len(self.parents)

    @property
    def is_closed(self) -> bool:
        return len(self.loops) > 0

    def children(self, i: int) -> tuple[int, ...]:
        return tuple(c for c, p in enumerate(self.parents) if p == i)

    def ancestors(self, i: int) -> tuple[int, ...]:
        """Joints on the path from the world to link i, i included, root first."""
        path = []
        while i >= 0:
            path.append(i)
            i = self.parents[i]
        return tuple(reversed(path))

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ValueError(f"unknown joint {name!r}; joints are {self.joint_names}") from None

    def replace(self, **changes) -> "Model":
        """A copy with ``changes`` (not re-validated), e.g. ``model.replace(tree_walk="scan")``."""
        if "tree_walk" in changes and changes["tree_walk"] not in WALKS:
            raise ValueError(f"tree_walk: expected one of {WALKS}, got {changes['tree_walk']!r}")
        return replace(self, **changes)

    def __repr__(self) -> str:
        kinds = "".join("R" if k == "revolute" else "P" for k in self.joint_kinds)
        return (
            f"Model(n={self.n}, joints={kinds}, actuated={len(self.actuated)}, "
            f"loops={len(self.loops)})"
        )


# ---------------------------------------------------------------------- validation helpers
def _finite_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name}: non-finite value at index {tuple(int(b) for b in bad)}")
    return a


def _check_frame(name: str, T: np.ndarray) -> None:
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-8 or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation part is not a proper rotation matrix")
    if np.max(np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0]))) > 0:
        raise ValueError(f"{name}: last row must be (0, 0, 0, 1)")


def _check_screw(i: int, kind: str, S: np.ndarray) -> None:
    w, v = S[:3], S[3:]
    if kind == "revolute":
        if abs(np.linalg.norm(w) - 1.0) > 1e-9 or abs(w @ v) > 1e-9:
            raise ValueError(
                f"screws[{i}]: a revolute screw must be (a, p x a) with |a| = 1, got {S}"
            )
    elif np.linalg.norm(w) > 0 or abs(np.linalg.norm(v) - 1.0) > 1e-9:
        raise ValueError(f"screws[{i}]: a prismatic screw must be (0, a) with |a| = 1, got {S}")


def _check_inertia(i: int, name: str, G: np.ndarray) -> None:
    """G must be symmetric, with m >= 0; either zero (a massless virtual link) or positive
    definite with principal moments obeying the triangle inequality."""
    where = f"inertias[{i}] (joint {name!r})"
    if np.max(np.abs(G - G.T)) > 1e-9 * max(1.0, np.max(np.abs(G))):
        raise ValueError(f"{where}: generalized inertia is not symmetric")
    m = G[3, 3]
    if m < 0:
        raise ValueError(f"{where}: negative mass {m}")
    if np.max(np.abs(G)) == 0.0:
        return
    if m <= 0:
        raise ValueError(f"{where}: zero mass with non-zero rotational inertia")
    if np.max(np.abs(G[3:, 3:] - m * np.eye(3))) > 1e-9 * m:
        raise ValueError(f"{where}: lower-right block must be m * I")
    r_hat = G[:3, 3:] / m
    Ic = G[:3, :3] + m * r_hat @ r_hat
    eig = np.linalg.eigvalsh(0.5 * (Ic + Ic.T))
    if eig[0] <= 0:
        raise ValueError(f"{where}: rotational inertia is not positive definite (eigenvalues {eig})")
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise ValueError(f"{where}: principal moments {eig} violate the triangle inequality")
