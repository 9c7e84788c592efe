"""lie_opt.robots (the offline registry) and URDF fidelity: every URDF robot of the registry, as
loaded, against Pinocchio's reading of the same file (inverse dynamics and mass matrix on random
states); the loader's changes (inertia taken from the URDF, friction set aside) named in warnings.
"""

import pickle
import warnings

import jax
import numpy as np
import pinocchio as pin
import pytest

import lie_opt
from lie_opt.robots import ROBOTS, Robot
from tolerances import assert_close

URDF_ROBOTS = [name for name, r in ROBOTS.items() if r.format == "urdf"]


def _quiet_load(name, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return lie_opt.robots.load(name, **kwargs)


def test_every_registry_robot_is_installed_with_the_dev_extra():
    # example-robot-data is in the dev extra: a missing install fails here rather than skipping.
    assert lie_opt.robots.list() == tuple(ROBOTS)
    assert set(lie_opt.robots.list(installed=False)) == set(ROBOTS)


def test_unknown_robot_names_the_registry():
    with pytest.raises(ValueError, match=r"^name: unknown robot 'nope'; the registry has \('two_link'"):
        lie_opt.robots.load("nope")


def test_missing_package_says_what_to_install(monkeypatch):
    monkeypatch.setitem(ROBOTS, "ghost", Robot("ghost", "no-such-package-xyz", "a.urdf", "absent"))
    assert "ghost" not in lie_opt.robots.list() and "ghost" in lie_opt.robots.list(installed=False)
    with pytest.raises(ValueError, match=r"needs the package 'no-such-package-xyz'.*pip install no-such-package-xyz"):
        lie_opt.robots.load("ghost")


def _pinocchio_state(pm, model, q, qd, qdd):
    """(q, v, a) in Pinocchio's joint order and configuration space (continuous joints have
    nq = 2: cos, sin), and the permutation from lie_opt's joint order to Pinocchio's v."""
    names = [pm.names[i] for i in range(1, pm.njoints)]
    perm = [names.index(j) for j in model.joint_names]
    qp, vp, ap = np.zeros(pm.nq), np.zeros(pm.nv), np.zeros(pm.nv)
    for k, i in enumerate(perm):
        jm = pm.joints[i + 1]
        vp[jm.idx_v], ap[jm.idx_v] = qd[k], qdd[k]
        if jm.nq == 2:
            qp[jm.idx_q : jm.idx_q + 2] = np.cos(q[k]), np.sin(q[k])
        else:
            qp[jm.idx_q] = q[k]
    return qp, vp, ap, [pm.joints[i + 1].idx_v for i in perm]


@pytest.mark.parametrize("name", URDF_ROBOTS)
def test_urdf_robot_matches_pinocchio(name):
    model = _quiet_load(name)
    pm = pin.buildModelFromUrdf(str(lie_opt.robots.path(name)))
    pd = pm.createData()
    assert pm.nv == model.n, f"{name}: Pinocchio has {pm.nv} dofs, lie_opt {model.n}"
    # Pinocchio's rnea is the rigid-body part: drop the joint-space terms (URDF damping).
    rigid = model.replace(damping=0 * model.damping, armature=0 * model.armature,
                          stiffness=0 * model.stiffness)
    tau_fn = jax.jit(jax.vmap(lambda q, qd, qdd: lie_opt.inverse_dynamics(rigid, q, qd, qdd)))
    m_fn = jax.jit(jax.vmap(lambda q: lie_opt.mass_matrix(rigid, q)))
    rng = np.random.default_rng(7)
    lim = np.asarray(model.joint_range)
    lo, hi = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.pi), np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.pi)
    Q = rng.uniform(lo, hi, (3, model.n))
    QD, QDD = rng.uniform(-1, 1, (2, 3, model.n))
    tau, M = np.asarray(tau_fn(Q, QD, QDD)), np.asarray(m_fn(Q))
    for k in range(3):
        qp, vp, ap, idx = _pinocchio_state(pm, model, Q[k], QD[k], QDD[k])
        tau_p = pin.rnea(pm, pd, qp, vp, ap)[idx]
        Mp = pin.crba(pm, pd, qp)
        Mp = (np.triu(Mp) + np.triu(Mp, 1).T)[np.ix_(idx, idx)]
        assert_close(tau[k], tau_p, "id_vs_pinocchio", f"{name} state {k}: inverse dynamics")
        assert_close(M[k], Mp, "id_vs_pinocchio", f"{name} state {k}: mass matrix")


_MASSLESS = """<robot name="t">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <link name="l1"><inertial><origin xyz="0.1 0 0" rpy="0.1 0.2 0.3"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>
  <joint name="f1" type="fixed"><parent link="l1"/><child link="tool"/><origin xyz="0.3 0 0" rpy="0 1.0 0"/></joint>
  <link name="tool"><inertial><origin xyz="0 0 0.05" rpy="0.4 0 0.2"/><mass value="0"/>
    <inertia ixx="0.2" ixy="0.01" ixz="0" iyy="0.25" iyz="0" izz="0.15"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="tool"/><child link="l2"/>
    <origin xyz="0 0 0.2" rpy="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <link name="l2"><inertial><origin xyz="0 0.1 0" rpy="0 0 0"/><mass value="0.5"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.006"/></inertial></link>
</robot>"""


def test_massless_link_inertia_is_kept_as_pinocchio_does_and_named(tmp_path):
    path = tmp_path / "massless.urdf"
    path.write_text(_MASSLESS)
    with pytest.warns(UserWarning, match=r"links \['j1'\].*massless links with a rotational inertia \(tool\)"):
        model = lie_opt.load_urdf(path)
    pm = pin.buildModelFromUrdf(str(path))
    pd = pm.createData()
    q = np.array([0.3, -0.4])
    Mp = pin.crba(pm, pd, q)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    assert_close(lie_opt.mass_matrix(model, q), Mp, "id_vs_pinocchio", "massless link kept")
    # MuJoCo's own reading drops the tool's 0.2-0.3 kg m^2: the comparison above can fail.
    mujoco_reading = lie_opt.from_mujoco(model.source.mjmodel())
    assert np.abs(np.asarray(lie_opt.mass_matrix(mujoco_reading, q)) - Mp).max() > 0.05


def test_friction_is_refused_unless_set_aside_with_a_warning_per_joint():
    path = lie_opt.robots.path("z1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match=r"joint 'joint1': frictionloss is not supported \(pass ignore_friction=True"):
            lie_opt.load_urdf(path)
    with pytest.warns(UserWarning) as record:
        model = lie_opt.load_urdf(path, ignore_friction=True)
    ignored = [str(w.message) for w in record if "frictionloss" in str(w.message)]
    assert len(ignored) == model.n and all("ignored (ignore_friction=True)" in m for m in ignored)
    # Replay and rendering simulate what the model models: the source has no friction either.
    assert not model.source.mjmodel().dof_frictionloss.any()


def test_mujoco_source_round_trips_and_keys_jit_caches_by_content():
    a, b = lie_opt.models.two_link(), lie_opt.models.two_link()
    assert a.source is not b.source and a.source == b.source and hash(a.source) == hash(b.source)
    assert pickle.loads(pickle.dumps(a)).source == a.source
    mj = a.source.mjmodel()
    assert mj.nq == a.n and mj.nbody == len(a.body_names)
    assert lie_opt.models.rower().source != a.source
    # Same content -> the same static metadata: one compilation serves both models.
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
