"""MJCF generators for test and benchmark models.

Every function returns an MJCF XML string that ``mujoco.MjModel.from_xml_string`` loads. Common
to all of them (the conventions of the case-study files in this directory):

- ``<compiler angle="radian" inertiafromgeom="false" autolimits="false"/>``: angles (joint ``ref``)
  are in radians and every body's mass comes only from its explicit ``<inertial>``; geoms are
  visual (``contype = conaffinity = 0``, no contacts).
- ``<option timestep="0.001" integrator="RK4"/>``, gravity 9.81 m/s^2 along -z unless switched off.
- Joints are ``hinge`` or ``slide`` only; no damping, armature, springs, friction or limits.
- A ``<motor>`` (gear 1, no control limits) on every joint, in joint order, except in
  :func:`four_bar_xml`, where only the crank is actuated.
- Numbers are written with ``repr`` (shortest round-trip form), so the doubles MuJoCo parses are
  exactly the ones computed here.

Rotated inertias are written with ``fullinertia="Ixx Iyy Izz Ixy Ixz Iyz"`` about the centre of
mass in body coordinates; MuJoCo diagonalises them at compile time (``body_inertia`` holds the
principal moments and ``body_iquat`` the principal axes), so a loader reading an ``MjModel`` must
rotate them back: ``I_body = R(body_iquat) diag(body_inertia) R(body_iquat)^T`` about
``body_ipos``.
"""

from __future__ import annotations

import numpy as np

from .._src.mjcf import quat_to_matrix

__all__ = [
    "random_chain_xml",
    "branched_tree_xml",
    "planar_chain_xml",
    "four_bar_xml",
    "multi_joint_body_xml",
]

_GRAVITY = 9.81
# Hinges of the planar models turn about -y: positive angles are counterclockwise in the
# standard view (x right, z up, looking along +y), as in two_link.xml.
_PLANAR_AXIS = "0 -1 0"


def _f(x: float) -> str:
    """Shortest string that parses back to exactly the same double."""
    return repr(float(x))


def _v(values: np.ndarray | list[float] | tuple[float, ...]) -> str:
    return " ".join(_f(x) for x in np.asarray(values, dtype=float).ravel())


def _header(model: str, gravity: bool = True) -> str:
    g = f"0 0 {_f(-_GRAVITY)}" if gravity else "0 0 0"
    return (
        f'<mujoco model="{model}">\n'
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="false"/>\n'
        f'  <option timestep="0.001" integrator="RK4" gravity="{g}"/>\n'
        "  <default>\n"
        '    <joint limited="false" damping="0" armature="0" stiffness="0" frictionloss="0"/>\n'
        '    <geom contype="0" conaffinity="0" rgba="0.6 0.6 0.7 1"/>\n'
        '    <motor gear="1" ctrllimited="false"/>\n'
        '    <equality solref="0.002 1" solimp="0.9999 0.9999 0.001"/>\n'
        "  </default>\n"
    )


def _motors(joints: list[str]) -> str:
    lines = ["  <actuator>"]
    lines += [f'    <motor name="{j}" joint="{j}"/>' for j in joints]
    lines.append("  </actuator>")
    return "\n".join(lines) + "\n"


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed unit quaternion (w, x, y, z) with w >= 0."""
    q = _unit(rng.normal(size=4))
    return q if q[0] >= 0 else -q


def _planar_quat(angle: float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` about (0, -1, 0) (counterclockwise in the x-z view)."""
    return np.array([np.cos(angle / 2), 0.0, -np.sin(angle / 2), 0.0])


def _random_inertial(
    rng: np.random.Generator,
    mass_range: tuple[float, float] = (0.5, 2.0),
    com_scale: float = 0.1,
    spread_range: tuple[float, float] = (0.002, 0.05),
) -> str:
    """A random ``<inertial>`` with a rotated, positive-definite inertia.

    The principal moments are built from random positive second moments s_i of the mass
    distribution, I_1 = m (s_2 + s_3) etc., so they satisfy the triangle inequality strictly;
    they are rotated by a random rotation and written as ``fullinertia``.
    """
    mass = rng.uniform(*mass_range)
    s = mass * rng.uniform(*spread_range, size=3)
    principal = np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
    rot = quat_to_matrix(_random_quat(rng))
    inertia = rot @ np.diag(principal) @ rot.T
    com = rng.uniform(-com_scale, com_scale, size=3)
    full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    return f'<inertial pos="{_v(com)}" mass="{_f(mass)}" fullinertia="{_v(full)}"/>'


def random_chain_xml(
    n: int, seed: int = 0, prismatic_fraction: float = 0.3, gravity: bool = True
) -> str:
    """Spatial serial chain of ``n`` bodies with random geometry and inertia.

    Body i (named ``link{i}``, parent ``link{i-1}``, ``link0`` on the world) has a random offset
    ``pos`` (uniform in [-0.3, 0.3]^3) and a random orientation ``quat`` relative to its parent,
    and exactly one joint ``j{i}``: a slide with probability ``prismatic_fraction``, else a hinge,
    with a random unit axis and a random joint ``pos`` in [-0.1, 0.1]^3 in the body frame (for
    MuJoCo a slide's ``pos`` only places its visual; the motion is along the axis alone). The
    inertia is random (mass in [0.5, 2] kg, centre of mass in [-0.1, 0.1]^3, principal moments
    satisfying the triangle inequality, random principal axes) and written as ``fullinertia``.
    Every joint has a motor. Deterministic: the same (n, seed, prismatic_fraction) give the same
    string.

    Args:
        n: number of bodies (= joints), n >= 1.
        seed: seed of the ``numpy.random.Generator``.
        prismatic_fraction: probability that a joint is a slide, in [0, 1].
        gravity: gravity 9.81 m/s^2 along -z if True, else none.

    Returns:
        The MJCF XML string.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not 0.0 <= prismatic_fraction <= 1.0:
        raise ValueError(f"prismatic_fraction must lie in [0, 1], got {prismatic_fraction}")
    rng = np.random.default_rng(seed)
    out = [_header(f"random_chain_{n}_seed{seed}", gravity), "  <worldbody>\n"]
    joints = []
    closing = []
    for i in range(n):
        pos = rng.uniform(-0.3, 0.3, size=3)
        quat = _random_quat(rng)
        kind = "slide" if rng.random() < prismatic_fraction else "hinge"
        axis = _unit(rng.normal(size=3))
        jpos = rng.uniform(-0.1, 0.1, size=3)
        inertial = _random_inertial(rng)
        ind = "  " * (i + 2)
        out.append(f'{ind}<body name="link{i}" pos="{_v(pos)}" quat="{_v(quat)}">\n')
        out.append(
            f'{ind}  <joint name="j{i}" type="{kind}" axis="{_v(axis)}" pos="{_v(jpos)}"/>\n'
        )
        out.append(f"{ind}  {inertial}\n")
        out.append(f'{ind}  <geom type="sphere" size="0.03"/>\n')
        joints.append(f"j{i}")
        closing.append(f"{ind}</body>\n")
    out += closing[::-1]
    out.append("  </worldbody>\n")
    out.append(_motors(joints))
    out.append("</mujoco>\n")
    return "".join(out)


def branched_tree_xml(seed: int = 0) -> str:
    """Small humanoid-like kinematic tree with 13 joints (11 hinges, 2 slides).

    Topology (body: joint, type, nominal axis in the body frame)::

        torso      torso_yaw      hinge z     (on the world, 1 m up)
          head       neck           hinge y
          l_thigh    l_hip          hinge y
            l_shank    l_knee         hinge y
              l_foot     l_ankle        hinge x
          r_thigh    r_hip          hinge x
            r_shank    r_knee_slide   slide z   (telescoping shank)
              r_foot     r_ankle        hinge y
          l_upper_arm l_shoulder    hinge y
            l_forearm  l_elbow        hinge y
              l_hand     l_wrist        hinge x
          r_upper_arm r_shoulder    hinge x
            r_forearm  r_forearm_slide slide z  (telescoping forearm)

    MuJoCo numbers the joints depth-first in this order, so the parent array is branched
    (e.g. ``l_thigh``'s parent is ``torso``, not ``head``). ``seed`` randomises, deterministically,
    the nominal axes (tilted by about 0.2 rad), the body offsets (+-2 cm), small body rotations,
    the joint positions, and the inertias (rotated, via ``fullinertia``). Every joint has a motor.

    Args:
        seed: seed of the ``numpy.random.Generator``.

    Returns:
        The MJCF XML string.
    """
    rng = np.random.default_rng(seed)
    ex, ey, ez = np.eye(3)
    # name, parent, nominal pos, joint name, type, nominal axis, mass range
    spec = [
        ("torso", None, (0.0, 0.0, 1.0), "torso_yaw", "hinge", ez, (8.0, 12.0)),
        ("head", "torso", (0.0, 0.0, 0.35), "neck", "hinge", ey, (3.0, 5.0)),
        ("l_thigh", "torso", (0.0, 0.1, -0.3), "l_hip", "hinge", ey, (4.0, 7.0)),
        ("l_shank", "l_thigh", (0.0, 0.0, -0.4), "l_knee", "hinge", ey, (2.0, 4.0)),
        ("l_foot", "l_shank", (0.0, 0.0, -0.4), "l_ankle", "hinge", ex, (0.5, 1.5)),
        ("r_thigh", "torso", (0.0, -0.1, -0.3), "r_hip", "hinge", ex, (4.0, 7.0)),
        ("r_shank", "r_thigh", (0.0, 0.0, -0.4), "r_knee_slide", "slide", ez, (2.0, 4.0)),
        ("r_foot", "r_shank", (0.0, 0.0, -0.4), "r_ankle", "hinge", ey, (0.5, 1.5)),
        ("l_upper_arm", "torso", (0.0, 0.2, 0.25), "l_shoulder", "hinge", ey, (1.5, 2.5)),
        ("l_forearm", "l_upper_arm", (0.0, 0.0, -0.3), "l_elbow", "hinge", ey, (1.0, 2.0)),
        ("l_hand", "l_forearm", (0.0, 0.0, -0.25), "l_wrist", "hinge", ex, (0.3, 0.6)),
        ("r_upper_arm", "torso", (0.0, -0.2, 0.25), "r_shoulder", "hinge", ex, (1.5, 2.5)),
        ("r_forearm", "r_upper_arm", (0.0, 0.0, -0.3), "r_forearm_slide", "slide", ez, (1.0, 2.0)),
    ]
    children: dict[str | None, list[int]] = {}
    for k, s in enumerate(spec):
        children.setdefault(s[1], []).append(k)
    body_xml: dict[int, list[str]] = {}
    for k, (name, _parent, pos, jname, kind, axis, mrange) in enumerate(spec):
        p = np.asarray(pos) + rng.uniform(-0.02, 0.02, size=3)
        q = _unit(np.array([1.0, *rng.normal(scale=0.1, size=3)]))
        a = _unit(axis + rng.normal(scale=0.2, size=3))
        jpos = rng.uniform(-0.03, 0.03, size=3)
        inertial = _random_inertial(rng, mass_range=mrange, com_scale=0.1, spread_range=(0.003, 0.03))
        body_xml[k] = [
            f'<body name="{name}" pos="{_v(p)}" quat="{_v(q)}">',
            f'  <joint name="{jname}" type="{kind}" axis="{_v(a)}" pos="{_v(jpos)}"/>',
            f"  {inertial}",
            '  <geom type="sphere" size="0.05"/>',
        ]

    def emit(k: int, depth: int) -> list[str]:
        ind = "  " * depth
        lines = [ind + line for line in body_xml[k]]
        for c in children.get(spec[k][0], []):
            lines += emit(c, depth + 1)
        lines.append(ind + "</body>")
        return lines

    lines = [_header(f"branched_tree_seed{seed}", True) + "  <worldbody>"]
    for k in children[None]:
        lines += emit(k, 2)
    lines.append("  </worldbody>")
    xml = "\n".join(lines) + "\n"
    # motors in MuJoCo's joint order (depth-first = the order of `spec`, by construction)
    return xml + _motors([s[3] for s in spec]) + "</mujoco>\n"


def planar_chain_xml(n: int, link_length: float = 1.0, link_mass: float = 1.0) -> str:
    """Planar serial chain of ``n`` hinges in the vertical x-z plane (benchmark model).

    Uniform thin rods along the body x axis (length ``link_length``, mass ``link_mass``,
    inertia m l^2 / 12 about y and z at the centre, m r^2 / 2 with r = 10 mm about the rod axis),
    joint i at the end of link i-1, all axes (0, -1, 0) (positive = counterclockwise in the
    standard view); at qpos = 0 the chain is straight along +x. Gravity -z. With the defaults,
    ``planar_chain_xml(2)`` is dynamically identical to ``two_link.xml``. Joints ``j0 ... j{n-1}``
    all have motors.

    Args:
        n: number of links, n >= 1 (the benchmarks use 2, 7, 14, 28, 64).
        link_length: length of each rod in m.
        link_mass: mass of each rod in kg.

    Returns:
        The MJCF XML string.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if link_length <= 0 or link_mass <= 0:
        raise ValueError("link_length and link_mass must be positive")
    l, m = float(link_length), float(link_mass)
    i_t = m * l * l / 12.0
    i_a = m * 0.01**2 / 2.0
    out = [_header(f"planar_chain_{n}", True), "  <worldbody>\n"]
    closing = []
    for i in range(n):
        ind = "  " * (i + 2)
        pos = "0 0 0" if i == 0 else f"{_f(l)} 0 0"
        out.append(f'{ind}<body name="link{i}" pos="{pos}">\n')
        out.append(f'{ind}  <joint name="j{i}" type="hinge" axis="{_PLANAR_AXIS}"/>\n')
        out.append(
            f'{ind}  <inertial pos="{_f(l / 2)} 0 0" mass="{_f(m)}" '
            f'diaginertia="{_f(i_a)} {_f(i_t)} {_f(i_t)}"/>\n'
        )
        out.append(f'{ind}  <geom type="capsule" size="0.02" fromto="0 0 0 {_f(l)} 0 0"/>\n')
        closing.append(f"{ind}</body>\n")
    out += closing[::-1]
    out.append("  </worldbody>\n")
    out.append(_motors([f"j{i}" for i in range(n)]))
    out.append("</mujoco>\n")
    return "".join(out)


def four_bar_xml() -> str:
    """Planar crank-rocker four-bar linkage closed by ``<equality><connect>``.

    Grashof crank-rocker: ground d = 0.55 m, crank a = 0.2 m (shortest, fully rotatable),
    coupler b = 0.6 m, rocker c = 0.5 m (a + b = 0.8 <= c + d = 1.05). Two hinge chains from the
    world, in the vertical x-z plane, all axes (0, -1, 0):

        world -> crank   (joint ``crank``, at the origin; ACTUATED, the only motor)
              -> coupler (joint ``coupler``, passive, at the crank's end, crank frame (a, 0, 0))
        world -> rocker  (joint ``rocker``, passive, at (d, 0, 0))

    closed by ``<connect body1="coupler" body2="rocker" anchor="b 0 0"/>``: the coupler's far end
    coincides with the rocker's end (rocker frame (c, 0, 0) up to rounding, ~1e-16). At qpos = 0
    the crank points straight up (+z) and the linkage is in its open (elbow-up) assembly, closed
    to < 1e-15. Each body's x axis runs along its link. Rods: 1 kg/m, inertia m l^2 / 12.
    1 DOF: the crank is independent, coupler and rocker are dependent. Of the 3 connect rows,
    the one along y has an identically zero Jacobian. qpos order: crank, coupler, rocker.

    Returns:
        The MJCF XML string.
    """
    a, b, c, d = 0.2, 0.6, 0.5, 0.55
    theta = np.pi / 2
    crank_end = a * np.array([np.cos(theta), np.sin(theta)])
    pivot = np.array([d, 0.0])
    # intersection of |E - crank_end| = b and |E - pivot| = c, the upper (open) one
    delta = pivot - crank_end
    dist = np.linalg.norm(delta)
    along = (b * b - c * c + dist * dist) / (2 * dist)
    h = np.sqrt(b * b - along * along)
    u = delta / dist
    perp = np.array([-u[1], u[0]])
    cand = [crank_end + along * u + s * h * perp for s in (1.0, -1.0)]
    joint_pt = max(cand, key=lambda p: p[1])
    phi_coupler = np.arctan2(*(joint_pt - crank_end)[::-1])
    phi_rocker = np.arctan2(*(joint_pt - pivot)[::-1])

    def rod(length: float) -> str:
        mass = 1.0 * length
        i_t = mass * length * length / 12.0
        i_a = mass * 0.01**2 / 2.0
        return (
            f'<inertial pos="{_f(length / 2)} 0 0" mass="{_f(mass)}" '
            f'diaginertia="{_f(i_a)} {_f(i_t)} {_f(i_t)}"/>'
        )

    def geom(length: float) -> str:
        return f'<geom type="capsule" size="0.015" fromto="0 0 0 {_f(length)} 0 0"/>'

    xml = _header("four_bar", True)
    xml += (
        "  <worldbody>\n"
        f'    <body name="crank" pos="0 0 0" quat="{_v(_planar_quat(theta))}">\n'
        f'      <joint name="crank" type="hinge" axis="{_PLANAR_AXIS}"/>\n'
        f"      {rod(a)}\n"
        f"      {geom(a)}\n"
        f'      <body name="coupler" pos="{_f(a)} 0 0" quat="{_v(_planar_quat(phi_coupler - theta))}">\n'
        f'        <joint name="coupler" type="hinge" axis="{_PLANAR_AXIS}"/>\n'
        f"        {rod(b)}\n"
        f"        {geom(b)}\n"
        "      </body>\n"
        "    </body>\n"
        f'    <body name="rocker" pos="{_f(d)} 0 0" quat="{_v(_planar_quat(phi_rocker))}">\n'
        f'      <joint name="rocker" type="hinge" axis="{_PLANAR_AXIS}"/>\n'
        f"      {rod(c)}\n"
        f"      {geom(c)}\n"
        "    </body>\n"
        "  </worldbody>\n"
        "  <equality>\n"
        f'    <connect name="loop" body1="coupler" body2="rocker" anchor="{_f(b)} 0 0"/>\n'
        "  </equality>\n"
    )
    xml += _motors(["crank"])
    return xml + "</mujoco>\n"


def multi_joint_body_xml() -> str:
    """Small chain exercising loader corner cases: two joints in one body, a joint-less (welded)
    body with its own inertia, and a joint ``ref``.

    Bodies and joints (qpos order j0, j1_hinge, j1_slide, j2_ref)::

        base      (on the world)  j0        hinge, axis z
          two_joint               j1_hinge  hinge, axis y, pos (0.05, 0, 0)   } both in one body,
                                  j1_slide  slide, axis x                     } in this order
            welded                (no joint: rigidly attached to two_joint, own rotated inertia)
              tip                 j2_ref    hinge, axis (0, 0.6, 0.8), ref = 0.4 rad

    MuJoCo semantics a loader must reproduce:

    - Several joints in one body act in XML order, each in the body frame as already moved by the
      previous ones: T = T_parent @ T_xml @ M_1(q_1) @ M_2(q_2), with a hinge
      M(q) = Trans(p) Rot(axis, q - ref) Trans(-p) about its ``pos`` p, and a slide
      M(q) = Trans(axis (q - ref)) (a slide's ``pos`` has no effect on the motion).
    - A body without joints moves with its parent (MuJoCo keeps it as its own body with the
      same ``body_weldid``); its inertia must be merged into, or carried along by, the parent.
    - ``ref`` (here 0.4 rad on ``j2_ref``) makes ``qpos0 = ref``: the XML pose is the pose at
      q = ref, and the joint's rotation is by q - ref.

    Every joint has a motor. Inertias are rotated (``fullinertia``), centres of mass offset.

    Returns:
        The MJCF XML string.
    """
    axis2 = np.array([0.0, 0.6, 0.8])
    xml = _header("multi_joint_body", True)
    xml += (
        "  <worldbody>\n"
        '    <body name="base" pos="0 0 0.5">\n'
        '      <joint name="j0" type="hinge" axis="0 0 1"/>\n'
        '      <inertial pos="0.1 0.02 -0.01" mass="1.5" '
        'fullinertia="0.02 0.03 0.025 0.002 -0.001 0.0015"/>\n'
        '      <geom type="capsule" size="0.03" fromto="0 0 0 0.3 0 0"/>\n'
        '      <body name="two_joint" pos="0.3 0 0" quat="0.9238795325112867 0 0 0.3826834323650898">\n'
        '        <joint name="j1_hinge" type="hinge" axis="0 1 0" pos="0.05 0 0"/>\n'
        '        <joint name="j1_slide" type="slide" axis="1 0 0"/>\n'
        '        <inertial pos="0.12 -0.01 0.02" mass="1.2" '
        'fullinertia="0.012 0.02 0.016 -0.001 0.0008 0.0005"/>\n'
        '        <geom type="capsule" size="0.025" fromto="0 0 0 0.2 0 0"/>\n'
        '        <body name="welded" pos="0.2 0.05 0" quat="0.8660254037844387 0.5 0 0">\n'
        '          <inertial pos="0.03 0 0.02" mass="0.7" '
        'fullinertia="0.004 0.005 0.006 0.0003 -0.0002 0.0001"/>\n'
        '          <geom type="box" size="0.04 0.03 0.02" pos="0.03 0 0.02"/>\n'
        '          <body name="tip" pos="0.25 0 0">\n'
        f'            <joint name="j2_ref" type="hinge" axis="{_v(axis2)}" ref="0.4"/>\n'
        '            <inertial pos="0.08 0.01 0" mass="0.5" '
        'fullinertia="0.002 0.003 0.0025 0.0001 0.0002 -0.0001"/>\n'
        '            <geom type="capsule" size="0.02" fromto="0 0 0 0.16 0 0"/>\n'
        "          </body>\n"
        "        </body>\n"
        "      </body>\n"
        "    </body>\n"
        "  </worldbody>\n"
    )
    xml += _motors(["j0", "j1_hinge", "j1_slide", "j2_ref"])
    return xml + "</mujoco>\n"
