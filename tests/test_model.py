"""Tests for lie_opt's models and their loading (model.py, mjcf.py): Model.build and
load_mjcf / from_mujoco / load_urdf, the same model from a path and from a compiled MjModel, and
bad input, which raises a ValueError (FileNotFoundError for a missing file) naming the
argument, field and index, or MJCF element at fault."""

import glob
import os
import re
import site
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

import lie_opt
from lie_opt import Model
from tolerances import assert_close

TWO_LINK = Path(lie_opt.__file__).parent / "models" / "two_link.xml"


def _good_arrays(n=2):
    """Arguments of a valid n-link chain for Model.build, as mutable numpy arrays."""
    screws = np.tile([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (n, 1))
    home = np.tile(np.eye(4), (n, 1, 1))
    home[1:, 0, 3] = 1.0
    m, r, Ic = 1.0, np.array([0.5, 0.0, 0.0]), np.diag([0.01, 0.08, 0.08])
    G = np.asarray(lie_opt.lie.spatial_inertia(m, r, Ic))
    return dict(
        parents=list(range(-1, n - 1)),
        joint_kinds=["revolute"] * n,
        screws=screws,
        home=home,
        inertias=np.tile(G, (n, 1, 1)),
    )


def _build(**changes):
    args = _good_arrays()
    args.update(changes)
    return Model.build(**args)


def test_built_models_and_problems_own_their_numbers():
    """A model or problem keeps the numbers it was built from when the caller's arrays change
    afterwards (the construction must copy, not share, a numpy buffer): many builds, since
    whether a buffer would be shared depends on its alignment."""
    for k in range(40):
        args = _good_arrays()
        model = Model.build(**args)
        start, goal = np.zeros((3, 2)), np.ones((3, 2))
        weight, limits = np.diag([1.0, 2.0]), np.array([50.0, 60.0])
        p = lie_opt.MinEffortProblem(model, start, goal, 1.0, 7, weight=weight, torque_limits=limits)
        kept = [np.array(a) for a in (model.screws, model.home, model.inertias, p.start, p.goal,
                                      p.weight, p.torque_limits)]
        for a in (args["screws"], args["home"], args["inertias"], start, goal, weight, limits):
            a[...] = 7.0 + k
        now = (model.screws, model.home, model.inertias, p.start, p.goal, p.weight, p.torque_limits)
        for name, before, after in zip(("screws", "home", "inertias", "start", "goal", "weight",
                                        "torque_limits"), kept, now):
            np.testing.assert_array_equal(np.asarray(after), before, err_msg=f"{name}, build {k}")


# --------------------------------------------------------------------------------------------
# loading


def test_load_mjcf_path_equals_from_mujoco():
    path = TWO_LINK
    a = lie_opt.load_mjcf(path)
    b = lie_opt.from_mujoco(mujoco.MjModel.from_xml_path(str(path)))
    for field in ("screws", "home", "inertias", "gravity"):
        assert_close(getattr(a, field), getattr(b, field), "lie_identity", field)


# --------------------------------------------------------------------------------------------
# Model.build


@pytest.mark.parametrize(
    "field,index",
    [("home", (1, 0, 3)), ("inertias", (0, 2, 2)), ("screws", (1, 4)), ("gravity", (2,))],
)
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_model_numbers_name_field_and_index(field, index, value):
    args = _good_arrays()
    args["gravity"] = np.array([0.0, 0.0, -9.81])
    args[field] = np.array(args[field], dtype=np.float64)
    args[field][index] = value
    with pytest.raises(ValueError, match=re.escape(f"{field}: non-finite value at index {index}")):
        Model.build(**args)


@pytest.mark.parametrize("field", ["armature", "damping", "stiffness", "springref"])
def test_non_finite_joint_terms(field):
    with pytest.raises(ValueError, match=re.escape(f"{field}: non-finite value at index (1,)")):
        _build(**{field: np.array([0.0, np.nan])})


@pytest.mark.parametrize("field", ["armature", "damping", "stiffness"])
def test_negative_joint_terms(field):
    with pytest.raises(ValueError, match=rf"^{field}: must be non-negative"):
        _build(**{field: np.array([0.1, -0.1])})


def test_negative_mass():
    args = _good_arrays()
    args["inertias"][1] = np.asarray(
        lie_opt.lie.spatial_inertia(-1.0, np.zeros(3), np.diag([0.1, 0.1, 0.1]))
    )
    with pytest.raises(ValueError, match=r"inertias\[1\] \(joint 'joint1'\): negative mass"):
        Model.build(**args)


def test_rotational_inertia_not_positive_definite():
    args = _good_arrays()
    args["inertias"][0] = np.asarray(
        lie_opt.lie.spatial_inertia(1.0, np.zeros(3), np.diag([0.1, 0.1, -0.01]))
    )
    with pytest.raises(ValueError, match=r"inertias\[0\] \(joint 'joint0'\).*not positive def"):
        Model.build(**args)


def test_principal_moments_violate_triangle_inequality():
    args = _good_arrays()
    args["inertias"][1] = np.asarray(
        lie_opt.lie.spatial_inertia(1.0, np.zeros(3), np.diag([0.01, 0.01, 0.1]))
    )
    with pytest.raises(ValueError, match=r"inertias\[1\].*triangle inequality"):
        Model.build(**args)


def test_asymmetric_or_malformed_inertia():
    args = _good_arrays()
    args["inertias"][0, 0, 1] += 0.5
    with pytest.raises(ValueError, match=r"inertias\[0\].*not symmetric"):
        Model.build(**args)
    args = _good_arrays()
    args["inertias"][1, 3:, 3:] = np.diag([1.0, 2.0, 1.0])
    with pytest.raises(ValueError, match=r"inertias\[1\].*m \* I"):
        Model.build(**args)
    args = _good_arrays()
    args["inertias"][0] = 0.0
    args["inertias"][0, :3, :3] = np.eye(3) * 0.1
    with pytest.raises(ValueError, match=r"inertias\[0\].*zero mass"):
        Model.build(**args)


def test_massless_link_is_allowed():
    args = _good_arrays()
    args["inertias"][0] = 0.0
    assert Model.build(**args).n == 2


@pytest.mark.parametrize("kind", ["ball", "free", "hinge", "Revolute", ""])
def test_unknown_joint_kind(kind):
    message = rf"^joint_kinds\[1\] = {re.escape(repr(kind))}: unknown joint type"
    with pytest.raises(ValueError, match=message):
        _build(joint_kinds=["revolute", kind])


def test_structural_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"^parents\[1\] = 1: .*topological"):
        _build(parents=[-1, 1])
    with pytest.raises(ValueError, match=r"^parents: a model needs at least one joint"):
        Model.build([], [], np.zeros((0, 6)), np.zeros((0, 4, 4)), np.zeros((0, 6, 6)))
    with pytest.raises(ValueError, match=r"^joint_kinds: expected 2 entries, got 1"):
        _build(joint_kinds=["revolute"])
    with pytest.raises(ValueError, match=r"^screws: expected shape \(2, 6\), got \(2, 3\)"):
        _build(screws=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"^home: expected shape \(2, 4, 4\)"):
        _build(home=np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match=r"^actuated: indices must be distinct"):
        _build(actuated=[0, 0])
    with pytest.raises(ValueError, match=r"^joint_names: expected 2 names"):
        _build(joint_names=["a"])
    with pytest.raises(ValueError, match=r"^joint_range: expected"):
        _build(joint_range=np.array([[1.0, -1.0], [0.0, 1.0]]))


def test_bad_screws_and_frames():
    bad = _good_arrays()["screws"]
    bad[1] = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match=r"^screws\[1\]: a revolute screw"):
        _build(screws=bad)
    bad = _good_arrays()["screws"]
    bad[0] = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]  # w . v != 0: a pitch, not a revolute joint
    with pytest.raises(ValueError, match=r"^screws\[0\]: a revolute screw"):
        _build(screws=bad)
    with pytest.raises(ValueError, match=r"^screws\[1\]: a prismatic screw"):
        _build(joint_kinds=["revolute", "prismatic"])
    home = _good_arrays()["home"]
    home[1, :3, :3] = np.diag([1.0, 1.0, -1.0])  # a reflection
    with pytest.raises(ValueError, match=r"^home\[1\]: rotation part"):
        _build(home=home)
    home = _good_arrays()["home"]
    home[0, 3, 3] = 2.0
    with pytest.raises(ValueError, match=r"^home\[0\]: last row"):
        _build(home=home)


# --------------------------------------------------------------------------------------------
# MJCF: unsupported features name the element


def _mjcf(joint_type="hinge", joint_extra="", body_extra="", tail="", option=""):
    return f"""
    <mujoco>
      {option}
      <worldbody>
        <body name="arm" {body_extra}>
          <joint name="shoulder" type="{joint_type}" {joint_extra}/>
          <geom size="0.1"/>
          <body name="forearm" pos="1 0 0">
            <joint name="elbow" type="hinge"/>
            <geom size="0.1"/>
          </body>
        </body>
      </worldbody>
      {tail}
    </mujoco>"""


def test_the_base_mjcf_is_fine():
    assert lie_opt.load_mjcf(_mjcf()).n == 2


@pytest.mark.parametrize(
    "xml,message",
    [
        (_mjcf(joint_type="free"), r"^joint 'shoulder': free joints are not supported"),
        (_mjcf(joint_type="ball"), r"^joint 'shoulder': ball joints are not supported"),
        (_mjcf(joint_extra='frictionloss="0.1"'), r"^joint 'shoulder': frictionloss"),
        (
            _mjcf(tail='<tendon><fixed name="cable"><joint joint="elbow" coef="1"/></fixed>'
                       '</tendon><actuator><motor name="pull" tendon="cable"/></actuator>'),
            r"^actuator 'pull': only joint transmissions",
        ),
        (
            _mjcf(tail='<worldbody><site name="s" pos="0 0 1"/></worldbody>'
                       '<actuator><motor name="push" site="s"/></actuator>'),
            r"^actuator 'push': only joint transmissions",
        ),
        (
            _mjcf(tail='<equality><joint name="couple" joint1="shoulder" joint2="elbow"/>'
                       "</equality>"),
            r"^equality 'couple'.*only connect and weld",
        ),
        (_mjcf(body_extra='gravcomp="1"'), r"^body 'arm': gravcomp is not supported"),
        (_mjcf(option='<option density="1.2"/>'), r"^option: fluid forces"),
    ],
    ids=["free", "ball", "frictionloss", "tendon_actuator", "site_actuator", "joint_equality",
         "gravcomp", "fluid"],
)
def test_unsupported_mjcf_feature_names_the_element(xml, message):
    with pytest.raises(ValueError, match=message):
        lie_opt.load_mjcf(xml)


def test_model_without_joints():
    xml = '<mujoco><worldbody><body name="b"><geom size=".1"/></body></worldbody></mujoco>'
    with pytest.raises(ValueError, match=r"^mjmodel: the model has no hinge or slide joints"):
        lie_opt.load_mjcf(xml)


def test_unknown_actuated_joint_name():
    with pytest.raises(ValueError, match=r"^actuated: unknown joint 'wrist'"):
        lie_opt.load_mjcf(TWO_LINK, actuated=["shoulder", "wrist"])


@pytest.mark.parametrize(
    "xml,detail",
    [
        ("<mujoco><worldbody><body></worldbody></mujoco>", "XML parse error"),
        ('<mujoco><worldbody><body><joint typo="1"/></body></worldbody></mujoco>',
         "unrecognized attribute: 'typo'"),
        ('<mujoco><worldbody><body><joint type="helix"/></body></worldbody></mujoco>',
         "invalid keyword: 'helix'"),
    ],
    ids=["unclosed", "bad_attribute", "bad_joint_type"],
)
def test_malformed_mjcf(xml, detail):
    with pytest.raises(ValueError, match=r"^path_or_xml: MuJoCo could not compile the MJCF") as e:
        lie_opt.load_mjcf(xml)
    assert detail in str(e.value)


def test_malformed_mjcf_file_names_the_file(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><body>")
    with pytest.raises(ValueError, match=r"^path_or_xml: MuJoCo could not compile"):
        lie_opt.load_mjcf(path)


def test_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"^path_or_xml: no such MJCF file"):
        lie_opt.load_mjcf(tmp_path / "nope.xml")
    with pytest.raises(FileNotFoundError, match=r"^path: no such URDF file .*nope\.urdf"):
        lie_opt.load_urdf(tmp_path / "nope.urdf")


# --------------------------------------------------------------------------------------------
# URDF


_URDF_OK = """<robot name="r">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.08" izz="0.08" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def test_the_base_urdf_is_fine(tmp_path):
    path = tmp_path / "ok.urdf"
    path.write_text(_URDF_OK)
    assert lie_opt.load_urdf(path).joint_names == ("j1",)


@pytest.mark.parametrize(
    "text,message",
    [
        (_URDF_OK.replace("</robot>", ""), r"^path: malformed URDF .*bad\.urdf"),
        ("<mujoco/>", r"^path: .*bad\.urdf.* is not a URDF \(root element <mujoco>\)"),
        (_URDF_OK.replace('<parent link="base"/>', '<parent link="missing"/>'),
         r"^path: MuJoCo could not compile the URDF .*bad\.urdf"),
    ],
    ids=["unclosed", "not_urdf", "unknown_parent"],
)
def test_malformed_urdf(tmp_path, text, message):
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        lie_opt.load_urdf(path)


def test_urdf_mimic_joint_is_dropped_with_a_warning_naming_it(tmp_path):
    text = _URDF_OK.replace("</robot>", """
  <link name="l2"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="j1"/></joint>
</robot>""")
    path = tmp_path / "mimic.urdf"
    path.write_text(text)
    with pytest.warns(UserWarning, match=r"<mimic> couplings are not supported; joints \['j2'\]"):
        model = lie_opt.load_urdf(path)
    assert "j2" in model.joint_names


def test_mjcf_joint_equality_is_rejected_naming_the_joints():
    xml = """<mujoco><worldbody>
      <body><joint name="a" type="hinge"/><geom size=".1"/>
        <body><joint name="b" type="hinge"/><geom size=".1"/></body></body>
    </worldbody><equality><joint joint1="b" joint2="a"/></equality></mujoco>"""
    with pytest.raises(ValueError, match=r"joint equality on 'b', 'a'"):
        lie_opt.load_mjcf(xml)


def test_example_robot_data_panda_loads_with_mimic_fingers_dropped():
    roots = [sys.prefix, *site.getsitepackages()]
    hits = [p for r in roots for p in glob.glob(os.path.join(
        r, "**", "example-robot-data", "robots", "panda_description", "urdf", "panda.urdf"),
        recursive=True)]
    if not hits:  # in the dev extra: a missing install fails, it does not skip
        pytest.fail("example-robot-data is not installed (pip install -e '.[dev]')")
    with pytest.warns(UserWarning, match="panda_finger_joint2"):
        model = lie_opt.load_urdf(hits[0])
    assert model.n == 9
