"""Models from MuJoCo: MJCF files or strings, URDF through MuJoCo's own compiler, or a compiled
``mujoco.MjModel``. MuJoCo does the parsing and compiling (frames, defaults, inertia from
geoms); this module only reads the compiled model.

What maps to what:
  * hinge / slide joints -> revolute / prismatic links, in MuJoCo's joint order, q = qpos
    (a joint ``ref`` is absorbed into the home frame, so q keeps MuJoCo's meaning);
  * a body with several joints -> a chain of links, massless but for the last;
  * a body without joints -> merged into its parent's link (its inertia added there);
  * ``<equality><connect|weld>`` -> loop closures; ``<motor joint=...>`` -> actuated joints;
  * armature, damping and joint stiffness -> the joint-space terms MuJoCo's inverse dynamics adds.
Unsupported (raise ValueError naming the element): free and ball joints, friction loss (unless
``ignore_friction=True``, which sets it aside with a warning per joint), gravity compensation, fluid forces, tendon or site transmissions, joint/tendon equality constraints.
Joint limits are kept as ``joint_range`` for the optimizer; MuJoCo's limit forces are not
modelled (they act only when a limit is violated).
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Sequence

import jax
import numpy as np

from . import lie
from .model import LoopClosure, Model, MujocoSource

__all__ = ["load_mjcf", "load_urdf", "from_mujoco"]


def _mujoco():
    import mujoco

    return mujoco


def load_mjcf(path_or_xml: str | os.PathLike, **kwargs) -> Model:
    """Load a model from an MJCF file path or an MJCF XML string (see :func:`from_mujoco`)."""
    mujoco = _mujoco()
    text = str(path_or_xml)
    try:
        if text.lstrip().startswith("<"):
            mj = mujoco.MjModel.from_xml_string(text)
        else:
            if not Path(text).is_file():
                raise FileNotFoundError(f"path_or_xml: no such MJCF file {text!r}")
            mj = mujoco.MjModel.from_xml_path(text)
    except ValueError as e:  # MuJoCo's compiler errors name the element and line
        raise ValueError(f"path_or_xml: MuJoCo could not compile the MJCF: {e}") from e
    return from_mujoco(mj, **kwargs)


def from_mujoco(mj, *, actuated: Sequence[str] | None = None, ignore_friction: bool = False) -> Model:
    """Build a :class:`Model` from a compiled ``mujoco.MjModel``.

    Args:
      mj: the compiled model (kept in the model's ``source`` for rendering and simulation).
      actuated: names of the actuated joints; by default the joints driven by ``<motor>`` (or any
        joint-transmission actuator), or every joint if the model has no actuator.
      ignore_friction: set joint friction loss aside (a warning names each joint) instead of
        refusing the model; the optimized torques then omit the friction a real drive would add.
    """
    mujoco = _mujoco()
    _check_supported(mj, mujoco, ignore_friction)

    def name(kind, i):
        s = mujoco.mj_id2name(mj, kind, i)
        return s if s else None

    nbody = mj.nbody
    body_link = [-1] * nbody
    body_off = [np.eye(4) for _ in range(nbody)]
    parents, kinds, screws, homes, jnames, inertia = [], [], [], [], [], []
    armature, damping, stiffness, springref, jrange = [], [], [], [], []
    link_of_joint: dict[int, int] = {}

    for b in range(1, nbody):
        p = int(mj.body_parentid[b])
        T_link_b = body_off[p] @ _pose(mj.body_pos[b], mj.body_quat[b])
        parent_link = body_link[p]
        j0, nj = int(mj.body_jntadr[b]), int(mj.body_jntnum[b])
        for j in range(j0, j0 + nj):
            S = _screw(mj, mujoco, j)
            ref = float(mj.qpos0[mj.jnt_qposadr[j]])
            k = len(parents)
            parents.append(parent_link)
            kinds.append("revolute" if mj.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE else "prismatic")
            screws.append(S)
            homes.append(T_link_b @ _exp_screw(S, -ref))
            jnames.append(name(mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}")
            inertia.append(np.zeros((6, 6)))
            dof = int(mj.jnt_dofadr[j])
            armature.append(float(mj.dof_armature[dof]))
            damping.append(float(mj.dof_damping[dof]))
            stiffness.append(float(mj.jnt_stiffness[j]))
            springref.append(float(mj.qpos_spring[mj.jnt_qposadr[j]]))
            limited = bool(mj.jnt_limited[j]) if hasattr(mj, "jnt_limited") else False
            jrange.append(mj.jnt_range[j] if limited else np.array([-np.inf, np.inf]))
            link_of_joint[j] = k
            parent_link, T_link_b = k, np.eye(4)
        body_link[b], body_off[b] = parent_link, T_link_b
        if parent_link >= 0:
            inertia[parent_link] = inertia[parent_link] + _body_inertia(mj, b, T_link_b)

    if not parents:
        raise ValueError("mjmodel: the model has no hinge or slide joints")

    return Model.build(
        parents,
        kinds,
        np.array(screws),
        np.array(homes),
        np.array(inertia),
        np.array(mj.opt.gravity),
        joint_names=jnames,
        actuated=_actuated(mj, mujoco, jnames, link_of_joint, actuated),
        body_names=[name(mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(nbody)],
        body_link=body_link,
        body_offset=np.array(body_off),
        loops=_loops(mj, mujoco, body_link, body_off, name),
        armature=np.array(armature),
        damping=np.array(damping),
        stiffness=np.array(stiffness),
        springref=np.array(springref),
        joint_range=np.array(jrange),
        source=MujocoSource.from_mjmodel(_as_modelled(mj)),
    )


def _as_modelled(mj):
    """The MuJoCo model as lie_opt models it, for simulation and rendering: friction loss set
    aside (only reachable with ``ignore_friction=True``) is removed there too."""
    if not np.any(mj.dof_frictionloss != 0):
        return mj
    import copy

    mj = copy.deepcopy(mj)
    mj.dof_frictionloss[:] = 0.0
    return mj


def result_mjmodel(result, purpose: str):
    """A fresh ``mujoco.MjModel`` of the model a solve's result was computed on (its
    ``Model.source``); ValueError naming ``result`` for a model built by hand."""
    model = result.problem.dynamics.model
    if model.source is None:
        raise ValueError(f"result: its model was built by hand (Model.source is None); {purpose} "
                         "needs a model loaded from MJCF, URDF or a mujoco.MjModel")
    mj = model.source.mjmodel()
    if mj.nq != model.n or mj.nv != model.n:
        raise ValueError(f"result: the MuJoCo model has nq = {mj.nq}, the model {model.n} joints")
    return mj


# ----------------------------------------------------------------------------- pieces
def _pose(pos, quat) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(np.asarray(quat, dtype=np.float64))
    T[:3, 3] = pos
    return T


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a MuJoCo quaternion (w, x, y, z), by MuJoCo's own conversion."""
    R = np.zeros(9)
    _mujoco().mju_quat2Mat(R, np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    return R.reshape(3, 3)


def _screw(mj, mujoco, j: int) -> np.ndarray:
    a = np.asarray(mj.jnt_axis[j], dtype=np.float64)
    a = a / np.linalg.norm(a)
    if mj.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
        return np.concatenate([a, np.cross(mj.jnt_pos[j], a)])
    return np.concatenate([np.zeros(3), a])


def _exp_screw(S: np.ndarray, theta: float) -> np.ndarray:
    """exp([S] theta) (4, 4) as a numpy array (docs/spatial_algebra.md §2); the identity for
    theta = 0 (a joint whose reference is zero, the usual case) without compiling exp."""
    if theta == 0.0:
        return np.eye(4)
    return np.asarray(lie.exp(np.asarray(S, dtype=np.float64) * theta))


def _body_inertia(mj, b: int, T_link_body: np.ndarray) -> np.ndarray:
    """G of body b expressed in its link's frame."""
    m = float(mj.body_mass[b])
    if m == 0.0 and not np.any(mj.body_inertia[b]):
        return np.zeros((6, 6))
    R = quat_to_matrix(mj.body_iquat[b])
    return _in_link_frame(_spatial_inertia(m, R @ np.diag(mj.body_inertia[b]) @ R.T, mj.body_ipos[b]),
                          T_link_body)


def _spatial_inertia(m: float, Ic: np.ndarray, r) -> np.ndarray:
    """G (eq. [20]) of a body of mass m, rotational inertia Ic about its centre of mass r, both
    in the body's frame (docs/spatial_algebra.md §4)."""
    r = np.asarray(r, dtype=np.float64)
    rh = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    return np.block([[Ic - m * rh @ rh, m * rh], [-m * rh, m * np.eye(3)]])


def _in_link_frame(G: np.ndarray, T_link_body: np.ndarray) -> np.ndarray:
    """Ad_{T_body_link}^T G Ad_{T_body_link}: a body's G moved to its link's frame."""
    Tbl = np.linalg.inv(T_link_body)
    Rb, pb = Tbl[:3, :3], Tbl[:3, 3]
    ph = np.array([[0, -pb[2], pb[1]], [pb[2], 0, -pb[0]], [-pb[1], pb[0], 0]])
    Ad = np.block([[Rb, np.zeros((3, 3))], [ph @ Rb, Rb]])
    return Ad.T @ G @ Ad


# ----------------------------------------------------------------------------- URDF inertials
def _urdf_origin(elem) -> np.ndarray:
    """The (4, 4) pose of a URDF ``<origin xyz rpy>`` (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    o = elem.find("origin")
    xyz = np.array((o.get("xyz") or "0 0 0").split(), float) if o is not None else np.zeros(3)
    r, p, y = np.array((o.get("rpy") or "0 0 0").split(), float) if o is not None else np.zeros(3)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                          [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                          [-sp, cp * sr, cp * cr]])
    T[:3, 3] = xyz
    return T


def _urdf_link_inertia(link) -> tuple[float, np.ndarray]:
    """(mass, G in the link's frame) of a URDF ``<link>``'s ``<inertial>`` (zeros if none)."""
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, np.zeros((6, 6))
    mass = inertial.find("mass")
    m = float(mass.get("value", 0.0)) if mass is not None else 0.0
    i = inertial.find("inertia")
    g = {k: float(i.get(k, 0.0)) if i is not None else 0.0
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                  [g["ixz"], g["iyz"], g["izz"]]])
    T = _urdf_origin(inertial)
    R = T[:3, :3]
    return m, _spatial_inertia(m, R @ I @ R.T, T[:3, 3])


def _urdf_inertias(root, model: Model) -> tuple[np.ndarray, list[str]]:
    """Each link's G summed from the URDF's ``<inertial>`` elements, and the URDF links whose
    inertia MuJoCo's importer did not keep as written (e.g. a massless link with a rotational
    inertia, which MuJoCo drops and Pinocchio keeps).

    Every URDF link is carried by the model link of its nearest ancestor that MuJoCo kept as a
    body (fixed joints are fused), at the pose composed from the fixed joints' origins.
    """
    parent_joint = {j.find("child").get("link"): j for j in root.iter("joint")
                    if j.find("child") is not None and j.find("parent") is not None}
    bodies = {name: b for b, name in enumerate(model.body_names)}
    offsets = np.asarray(model.body_offset)
    G = np.zeros((model.n, 6, 6))
    massless = []
    for link in root.iter("link"):
        name, T = link.get("name"), np.eye(4)
        while name not in bodies and name in parent_joint:  # fused into an ancestor's body
            joint = parent_joint[name]
            T = _urdf_origin(joint) @ T
            name = joint.find("parent").get("link")
        k = model.body_link[bodies[name]] if name in bodies else -1
        if k < 0:  # on the world
            continue
        m, G_link = _urdf_link_inertia(link)
        if m == 0.0 and np.any(G_link):
            massless.append(link.get("name"))
        G[k] += _in_link_frame(G_link, offsets[bodies[name]] @ T)
    return G, massless



def _check_supported(mj, mujoco, ignore_friction: bool = False) -> None:
    def jname(j):
        return mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"

    for j in range(mj.njnt):
        t = mj.jnt_type[j]
        if t == mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"joint {jname(j)!r}: free joints are not supported (fixed-base models only)")
        if t == mujoco.mjtJoint.mjJNT_BALL:
            raise ValueError(f"joint {jname(j)!r}: ball joints are not supported (use three hinges)")
    if np.any(mj.dof_frictionloss != 0):
        dofs = np.flatnonzero(mj.dof_frictionloss)
        if not ignore_friction:
            j = int(mj.dof_jntid[dofs[0]])
            raise ValueError(f"joint {jname(j)!r}: frictionloss is not supported (pass "
                             "ignore_friction=True to set it aside)")
        for d in dofs:
            warnings.warn(f"joint {jname(int(mj.dof_jntid[d]))!r}: frictionloss "
                          f"{float(mj.dof_frictionloss[d]):g} ignored (ignore_friction=True)", stacklevel=4)
    if hasattr(mj, "body_gravcomp") and np.any(mj.body_gravcomp != 0):
        b = int(np.flatnonzero(mj.body_gravcomp)[0])
        bname = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, b) or f"#{b}"
        raise ValueError(f"body {bname!r}: gravcomp is not supported")
    if mj.opt.density != 0 or mj.opt.viscosity != 0:
        raise ValueError("option: fluid forces (density, viscosity) are not supported")


def _actuated(mj, mujoco, jnames, link_of_joint, actuated) -> list[int]:
    if actuated is not None:
        out = []
        for a in actuated:
            if a not in jnames:
                raise ValueError(f"actuated: unknown joint {a!r}; joints are {tuple(jnames)}")
            out.append(jnames.index(a))
        return out
    out = []
    for a in range(mj.nu):
        if int(mj.actuator_trntype[a]) not in (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
            aname = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}"
            raise ValueError(f"actuator {aname!r}: only joint transmissions are supported")
        k = link_of_joint[int(mj.actuator_trnid[a, 0])]
        if k not in out:
            out.append(k)
    return sorted(out) if out else list(range(len(jnames)))


def _loops(mj, mujoco, body_link, body_off, name) -> list[LoopClosure]:
    loops = []
    for e in range(mj.neq):
        ename = name(mujoco.mjtObj.mjOBJ_EQUALITY, e) or f"equality{e}"
        if not mj.eq_active0[e]:
            continue
        t = mj.eq_type[e]
        if int(t) not in (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)):
            what = ""
            if int(t) == int(mujoco.mjtEq.mjEQ_JOINT):  # e.g. from a URDF <mimic>
                joints = [name(mujoco.mjtObj.mjOBJ_JOINT, int(j))
                          for j in (mj.eq_obj1id[e], mj.eq_obj2id[e]) if j >= 0]
                what = f" (joint equality on {', '.join(repr(j) for j in joints)})"
            raise ValueError(
                f"equality {ename!r}{what}: only connect and weld constraints are supported"
            )
        objs = []
        for obj in (mj.eq_obj1id[e], mj.eq_obj2id[e]):
            if mj.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
                b = int(mj.site_bodyid[obj])
                objs.append((b, _pose(mj.site_pos[obj], mj.site_quat[obj])))
            else:
                objs.append((int(obj), np.eye(4)))
        (b1, T1), (b2, T2) = objs
        d = np.asarray(mj.eq_data[e], dtype=np.float64)
        if t == mujoco.mjtEq.mjEQ_CONNECT:
            A, B = T1 @ _pose(d[0:3], [1, 0, 0, 0]), T2 @ _pose(d[3:6], [1, 0, 0, 0])
            kind = "connect"
            if mj.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
                A, B = T1, T2
        else:
            # MuJoCo's weld: frame relpose * anchor on body1 coincides with anchor on body2.
            anchor = _pose(d[0:3], [1, 0, 0, 0])
            A, B = T1 @ _pose(d[3:6], d[6:10]) @ anchor, T2 @ anchor
            kind = "weld"
            if mj.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
                A, B = T1, T2
        if body_link[b1] == body_link[b2]:
            raise ValueError(f"equality {ename!r}: both sides are on the same rigid link")
        loops.append(
            LoopClosure(
                link_a=body_link[b1],
                link_b=body_link[b2],
                kind=kind,
                name=ename,
                frame_a=np.asarray(body_off[b1] @ A),
                frame_b=np.asarray(body_off[b2] @ B),
            )
        )
    return loops


# ----------------------------------------------------------------------------- URDF
_MESH_FORMATS = (".stl", ".obj", ".msh")


def load_urdf(path: str | os.PathLike, package_dirs: Sequence[str | os.PathLike] = (), **kwargs) -> Model:
    """Load a URDF through MuJoCo's URDF compiler; each link's inertia is then summed from the
    URDF's ``<inertial>`` elements as written (a warning names the links where MuJoCo's reading
    differs, e.g. a massless link carrying a rotational inertia).

    ``<mimic>`` couplings (e.g. gripper fingers) are removed with a warning: the mimicking joint
    becomes an independent joint. ``package://NAME/...`` mesh paths are resolved against ``package_dirs`` and the folders above
    the URDF file; meshes that cannot be found (or that MuJoCo cannot read, e.g. COLLADA) are
    dropped with a warning — dynamics needs only each link's ``<inertial>``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: no such URDF file {str(path)!r}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"path: malformed URDF {str(path)!r}: {e}") from e
    if root.tag != "robot":
        raise ValueError(f"path: {str(path)!r} is not a URDF (root element <{root.tag}>)")
    search = [Path(p) for p in package_dirs] + list(path.resolve().parents)
    mimics = []
    for joint in root.iter("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
            mimics.append(joint.get("name"))
    if mimics:
        warnings.warn(
            f"load_urdf: <mimic> couplings are not supported; joints {mimics} are kept as "
            "independent joints",
            stacklevel=2,
        )
    dropped = []
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for elem in list(link.findall(tag)):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                resolved = _resolve_mesh(mesh.get("filename", ""), path.parent, search)
                if resolved is None:
                    link.remove(elem)
                    dropped.append(f"{link.get('name')}/{tag}")
                else:
                    mesh.set("filename", str(resolved))
    if dropped:
        warnings.warn(
            f"load_urdf: dropped {len(dropped)} visual/collision meshes that could not be found or "
            f"read (dynamics uses only <inertial>): {', '.join(dropped[:6])}"
            + (" ..." if len(dropped) > 6 else ""),
            stacklevel=2,
        )
    mujoco = _mujoco()
    try:
        mj = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    except ValueError as e:
        raise ValueError(f"path: MuJoCo could not compile the URDF {str(path)!r}: {e}") from e
    model = from_mujoco(mj, **kwargs)
    G, massless = _urdf_inertias(root, model)
    kept = np.asarray(model.inertias)  # float32 unless jax_enable_x64: compare to its precision
    tol = 1e4 * np.finfo(kept.dtype).eps * max(1.0, np.abs(G).max())
    changed = np.max(np.abs(G - kept), axis=(1, 2)) > tol
    if np.any(changed):
        why = (f"massless links with a rotational inertia ({', '.join(massless)}), which MuJoCo's "
               "importer drops" if massless else "MuJoCo's importer changed them")
        warnings.warn(
            f"load_urdf: links {[model.joint_names[k] for k in np.flatnonzero(changed)]} (named by "
            f"their joints) take their inertia from the URDF's <inertial> elements as written, as "
            f"Pinocchio does: {why}", stacklevel=2)
        model = model.replace(inertias=jax.numpy.asarray(G))
    return model


def _resolve_mesh(filename: str, base: Path, search: list[Path]) -> Path | None:
    if not filename.lower().endswith(_MESH_FORMATS):
        return None
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://"):].partition("/")
        for d in search:
            for cand in (d / pkg / rest, d / rest) if d.name != pkg else (d / rest,):
                if cand.is_file():
                    return cand.resolve()
        return None
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    cand = (base / filename) if not os.path.isabs(filename) else Path(filename)
    return cand.resolve() if cand.is_file() else None
