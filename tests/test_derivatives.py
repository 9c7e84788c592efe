"""Tests for lie_opt's derivative passes (derivatives.py, autodiff.py): the analytic first,
second and contracted second derivatives of the inverse dynamics against their autodiff twins
(lie_opt.autodiff), central finite differences, MuJoCo's finite-differenced inverse dynamics
(mjd_inverseFD) and Pinocchio's RNEA derivatives, the identities they must satisfy (zero
blocks, dtau/dqdd = M), dispatch on ``method``, vmap, and bad arguments."""

import functools
import tempfile
from pathlib import Path

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

import lie_opt
from lie_opt import autodiff as AD
from lie_opt._src import derivatives as D
from lie_opt._src.tree import AUTO_SCAN_THRESHOLD
from lie_opt._src.platforms import default_platform
from lie_opt.models.generators import branched_tree_xml, random_chain_xml

from tolerances import assert_close
from trees import random_tree

# Compile time dominates on CPU, so every pass is jitted once per model topology and vmapped over
# a small batch of states (random ones with a tip wrench, and one near q = qd = 0 without);
# model variants that only change array leaves (gravity off, joint-space terms) reuse the
# compile, and so do the finite differences (same batch size). Autodiff references beyond n = 3
# are traced with the tree walk in scan mode (compile time independent of n): the same
# jax.jacfwd / jax.hessian of the same RNEA.

MODELS = Path(lie_opt.__file__).parent / "models"


# ----------------------------------------------------------------------------- models
@functools.lru_cache(maxsize=None)
def model(name: str) -> lie_opt.Model:
    if name == "two_link":
        return lie_opt.load_mjcf(str(MODELS / "two_link.xml"))
    if name.startswith("chain"):
        n = int(name[5:])
        return lie_opt.load_mjcf(random_chain_xml(n, seed=n, prismatic_fraction=0.4))
    if name == "tree5":
        # 5 joints, parents (-1, 0, 1, 0, 3), one slide
        return random_tree([-1, 0, 1, 0, 3], ["revolute", "prismatic", "revolute", "revolute", "revolute"], seed=5)
    if name == "tree13":
        return lie_opt.load_mjcf(branched_tree_xml(seed=1))
    raise KeyError(name)


def variants(m: lie_opt.Model, seed: int = 0):
    """The model as given (gravity on), without gravity, and with armature/damping/springs.
    Only array leaves change, so jitted functions are not recompiled."""
    rng = np.random.default_rng(seed)
    n = m.n
    joint_terms = m.replace(
        armature=jnp.asarray(rng.uniform(0.0, 0.5, n)),
        damping=jnp.asarray(rng.uniform(0.0, 0.5, n)),
        stiffness=jnp.asarray(rng.uniform(0.0, 2.0, n)),
        springref=jnp.asarray(rng.normal(size=n)),
    )
    return {"gravity": m, "no_gravity": m.replace(gravity=jnp.zeros(3)), "joint_terms": joint_terms}


def states(n: int, seed: int, count: int = 3):
    """(count + 1) states: random ones with a random wrench on the last link, then one with
    near-zero angles, zero velocity and no wrench. Returns q, qd, qdd, lam (k, n), f_ext (k, n, 6)."""
    rng = np.random.default_rng(seed)
    q, qd, qdd, lam = (rng.normal(size=(count + 1, n)) for _ in range(4))
    q[-1] = 1e-9 * rng.normal(size=n)
    qd[-1] = 0.0
    f_ext = np.zeros((count + 1, n, 6))
    f_ext[:-1, -1] = rng.normal(size=(count, 6))
    return tuple(jnp.asarray(a) for a in (q, qd, qdd, lam, f_ext))


# ----------------------------------------------------------------------------- jitted passes
def _weights(lam, tau, J):
    """Multipliers that depend on the torques and their Jacobian, as a cost's L_tau does: the
    shared pass must hand its own tau and dtau/dx to them."""
    return lam * (1.0 + 1e-2 * tau) + 1e-2 * jnp.sum(J, 1)


def _analytic(m, q, qd, qdd, lam, f, full):
    tau, J = D.first_order(m, q, qd, qdd, f)
    out = {"tau": tau, "J": J, "H": D.inverse_dynamics_contracted_hessian(m, q, qd, qdd, lam, f)}
    # One pass for all three, the cost Hessian's per-sample route (TreeDynamics).
    shared = lie_opt.TreeDynamics(m, f).torques_jacobian_and_hessian(
        q, qd, qdd, lambda t, dt: _weights(lam, t, dt))
    out.update(tau_shared=shared[0], J_shared=shared[1], H_shared=shared[2])
    if full:
        out["T"] = D.inverse_dynamics_second_derivatives(m, q, qd, qdd, f)
    return out


def _autodiff(m, q, qd, qdd, lam, f, full):
    """full: True -> J and the tensor (jacfwd(jacfwd(tau)); its contraction with lam is the
    autodiff Hessian of lam . tau), False -> J and jax.hessian(lam . tau), None -> J only."""
    out = {"J": jnp.concatenate(AD.inverse_dynamics_derivatives_autodiff(m, q, qd, qdd, f), 1)}
    out["J_shared"] = out["J"]
    out["tau_shared"] = lie_opt.inverse_dynamics(m, q, qd, qdd, f)
    if full:
        out["T"] = AD.inverse_dynamics_second_derivatives_autodiff(m, q, qd, qdd, f)
        out["H"] = jnp.einsum("i,iab->ab", lam, out["T"])
        out["H_shared"] = jnp.einsum("i,iab->ab", _weights(lam, out["tau_shared"], out["J"]), out["T"])
    elif full is not None:
        out["H"] = AD.inverse_dynamics_contracted_hessian_autodiff(m, q, qd, qdd, lam, f)
    return out


@functools.lru_cache(maxsize=None)
def _batched(kind: str, mode: str, full: bool):
    """jit(vmap(...)) over states, model unbatched, traced with the given tree walk (the
    model's static ``tree_walk``, part of the cache key)."""
    fn = _analytic if kind == "analytic" else _autodiff
    g = jax.jit(jax.vmap(functools.partial(fn, full=full), in_axes=(None, 0, 0, 0, 0, 0)))

    def call(m, *args):
        return jax.tree.map(np.asarray, g(m.replace(tree_walk=mode), *args))

    return call


def _resolve(mode: str, n: int) -> str:
    return mode if mode != "auto" else ("scan" if n > AUTO_SCAN_THRESHOLD else "loop")


def analytic(m, args, full=False, mode="auto"):
    """tau (k, n), dtau/dx (k, n, 3n), lam . d2tau (k, 3n, 3n), if ``full`` d2tau (k, n, 3n, 3n)."""
    return _batched("analytic", _resolve(mode, m.n), bool(full))(m, *args)


def autodiff(m, args, full=False, mode="scan"):
    """The autodiff twins of :func:`analytic`: J, and H and T as ``full`` says (see _autodiff)."""
    return _batched("autodiff", _resolve(mode, m.n), full)(m, *args)


BATCH = 4  # states per call everywhere, so finite differences reuse the compiled passes

# Both tree-walk modes are checked against autodiff: unrolled loops (chains and a tree) and
# lax.scan (a chain and a tree). Autodiff references use scan beyond n = 3 (cheaper compiles).
# The full tensor is checked up to n = 7; at n = 13 the contracted pass is checked against
# finite differences of the analytic Jacobian (and against autodiff at n = 12).
CASES = {  # name: (analytic mode, autodiff mode, what autodiff computes: see _autodiff)
    "two_link": ("loop", "loop", True),
    "chain3": ("loop", "loop", True),
    "tree5": ("loop", "scan", True),
    "chain7": ("loop", "scan", True),
    "chain12": ("scan", "scan", False),
    "tree13": ("scan", "scan", None),
}


# ----------------------------------------------------------------------------- the main check
@pytest.mark.parametrize("name", list(CASES))
def test_analytic_derivatives(name):
    """Against autodiff: dtau/dx and lam . d2tau for every model, the full tensor up to n = 7,
    and the shared pass's tau, dtau/dx and (up to n = 7) its contraction with multipliers formed
    from its own tau and dtau/dx;
    each model with gravity, without, and with joint-space terms, with a tip wrench and at a
    near-zero state. Against central differences at one state. Identities: exact zero blocks
    (tau is linear in qdd; M does not depend on qd), symmetry, lam . tensor = contracted pass.
    The contracted pass symmetrizes its result (H = M + M^T), so its symmetry is checked
    against references that are not symmetrized: the transposed autodiff Hessian (jacfwd of
    jacfwd, or jax.hessian) and the transposed finite differences of lam . dtau/dx."""
    amode, admode, what = CASES[name]
    full = bool(what)
    m0 = model(name)
    n = m0.n
    for k, (variant, m) in enumerate(variants(m0).items()):
        args = states(n, seed=10 * n + k, count=BATCH - 1)
        got, ref = analytic(m, args, full, amode), autodiff(m, args, what, admode)
        for key in ref:
            assert_close(got[key], ref[key], "analytic_vs_autodiff", f"{name}/{variant} {key}")
        H = got["H"]
        assert np.all(H[:, 2 * n :, 2 * n :] == 0) and np.all(H[:, n : 2 * n, 2 * n :] == 0)
        if "H" in ref:
            assert_close(H, np.swapaxes(ref["H"], -1, -2), "analytic_vs_autodiff",
                         f"{name}/{variant} contracted pass = transposed autodiff Hessian")
        if full:
            T = got["T"]
            assert np.all(T[:, :, 2 * n :, 2 * n :] == 0)
            assert np.all(T[:, :, n : 2 * n, 2 * n :] == 0)
            assert_close(T, np.swapaxes(T, -1, -2), "derivative_symmetry", f"{name} d2tau symmetric")
            assert_close(T, np.swapaxes(ref["T"], -1, -2), "analytic_vs_autodiff",
                         f"{name}/{variant} d2tau = transposed autodiff tensor")
            lam_T = np.einsum("ki,kiab->kab", np.asarray(args[3]), T)
            assert_close(lam_T, H, "analytic_vs_autodiff", "lam . d2tau = contracted pass")

    # Central differences at one state of the joint-terms variant, BATCH states per call.
    q, qd, qdd, lam, f = (np.asarray(a[0]) for a in args)
    x = np.concatenate([q, qd, qdd])

    def passes_at(xs):
        chunks = []
        for s in range(0, len(xs), BATCH):
            c = xs[s : s + BATCH]
            c = np.concatenate([c, np.broadcast_to(x, (BATCH - len(c), 3 * n))])
            rep = lambda a: np.broadcast_to(a, (BATCH,) + a.shape)  # noqa: E731
            c_args = (c[:, :n], c[:, n : 2 * n], c[:, 2 * n :], rep(lam), rep(f))
            out = analytic(m, c_args, full, amode)
            chunks.append({key: v[: len(xs) - s] for key, v in out.items()})
        return {key: np.concatenate([c[key] for c in chunks]) for key in chunks[0]}

    h = 1e-6 * np.maximum(1.0, np.abs(x))
    pm = passes_at(np.concatenate([x + np.diag(h), x - np.diag(h)]))
    fd = {
        key: np.moveaxis((v[: 3 * n] - v[3 * n :]) / (2 * h.reshape((-1,) + (1,) * (v.ndim - 1))), 0, -1)
        for key, v in pm.items()
    }  # derivative axis last
    assert_close(got["J"][0], fd["tau"], "finite_difference", f"{name} dtau/dx")
    assert_close(got["J_shared"][0], fd["tau_shared"], "finite_difference", f"{name} shared dtau/dx")
    lam_fd = np.einsum("i,iab->ab", lam, fd["J"])
    assert_close(got["H"][0], lam_fd, "finite_difference", f"{name} lam.d2tau")
    assert_close(got["H"][0], lam_fd.T, "finite_difference", f"{name} lam.d2tau = transposed FD")
    if full:
        assert_close(got["T"][0], fd["J"], "finite_difference", f"{name} d2tau")


@pytest.mark.parametrize("name", ["two_link", "tree5"])
def test_dtau_dqdd_is_the_mass_matrix_and_tau_is_rnea(name):
    m = variants(model(name))["joint_terms"]
    n = m.n
    args = states(n, seed=4, count=BATCH - 1)
    got = analytic(m, args, bool(CASES[name][2]), CASES[name][0])
    M = np.asarray(jax.jit(jax.vmap(lambda q: lie_opt.mass_matrix(m, q)))(args[0]))
    assert_close(got["J"][:, :, 2 * n :], M, "analytic_vs_autodiff", "dtau/dqdd = M (armature in)")
    tau = jax.jit(jax.vmap(lambda q, qd, qdd, f: lie_opt.inverse_dynamics(m, q, qd, qdd, f)))
    q, qd, qdd, _, f = args
    assert_close(got["tau"], tau(q, qd, qdd, f), "analytic_vs_autodiff", "first_order's tau")


def test_public_functions_dispatch_on_method():
    m = variants(model("two_link"))["joint_terms"]
    args = states(m.n, seed=1, count=BATCH - 1)
    q, qd, qdd, lam, f = (a[0] for a in args)
    jitted = jax.jit(lie_opt.inverse_dynamics_derivatives, static_argnames="method")
    blocks = jitted(m, q, qd, qdd, f, method="analytic")
    assert len(blocks) == 3 and all(b.shape == (m.n, m.n) for b in blocks)
    J = analytic(m, args, True, "loop")["J"][0]
    assert_close(jnp.concatenate(blocks, 1), J, "analytic_vs_autodiff", "blocks")
    # f_ext=None is no wrench
    no_f = jitted(m, q, qd, qdd, method="analytic")
    zero_f = analytic(m, (*args[:4], jnp.zeros_like(args[4])), True, "loop")["J"][0]
    assert_close(jnp.concatenate(no_f, 1), zero_f, "analytic_vs_autodiff", "f_ext=None")
    # method="autodiff" is exactly the autodiff twin (same trace; nothing compiled)
    pairs = [
        (lambda: lie_opt.inverse_dynamics_derivatives(m, q, qd, qdd, f, method="autodiff"),
         lambda: AD.inverse_dynamics_derivatives_autodiff(m, q, qd, qdd, f)),
        (lambda: lie_opt.inverse_dynamics_second_derivatives(m, q, qd, qdd, f, method="autodiff"),
         lambda: AD.inverse_dynamics_second_derivatives_autodiff(m, q, qd, qdd, f)),
        (lambda: lie_opt.inverse_dynamics_contracted_hessian(m, q, qd, qdd, lam, f, method="autodiff"),
         lambda: AD.inverse_dynamics_contracted_hessian_autodiff(m, q, qd, qdd, lam, f)),
    ]
    for public, twin in pairs:
        assert str(jax.make_jaxpr(public)()) == str(jax.make_jaxpr(twin)())


def test_vmap_equals_a_loop():
    m = variants(model("two_link"))["joint_terms"]
    args = states(m.n, seed=2, count=BATCH - 1)
    batched = analytic(m, args, True, "loop")
    one = jax.jit(functools.partial(_analytic, full=False))
    for k in range(BATCH):
        single = one(m, *(a[k] for a in args))
        for key in single:
            assert_close(batched[key][k], single[key], "analytic_vs_autodiff", f"{key} state {k}")


# ----------------------------------------------------------------------------- bad input
def test_bad_arguments_name_the_argument():
    m = model("two_link")
    z = jnp.zeros(2)
    for fn, extra in (
        (lie_opt.inverse_dynamics_derivatives, ()),
        (lie_opt.inverse_dynamics_second_derivatives, ()),
        (lie_opt.inverse_dynamics_contracted_hessian, (z,)),
    ):
        with pytest.raises(ValueError, match="method"):
            fn(m, z, z, z, *extra, method="numeric")
        with pytest.raises(ValueError, match="qd"):
            fn(m, z, jnp.zeros(3), z, *extra)
        with pytest.raises(ValueError, match="f_ext"):
            fn(m, z, z, z, *extra, f_ext=jnp.zeros((2, 3)))
    with pytest.raises(ValueError, match="lam"):
        lie_opt.inverse_dynamics_contracted_hessian(m, z, z, z, jnp.zeros(5))


def test_first_derivatives_match_pinocchio():
    """An external oracle: Pinocchio's computeRNEADerivatives on the same MJCF (Pinocchio, package
    ``pin``, is in the dev extra: a missing install fails, it does not skip)."""
    import pinocchio as pin

    xml = random_chain_xml(7, seed=7, prismatic_fraction=0.4)  # = model("chain7")
    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as fh:
        fh.write(xml)
    pm = pin.buildModelFromMJCF(fh.name)
    Path(fh.name).unlink()
    pm = pm[0] if isinstance(pm, tuple) else pm
    data = pm.createData()
    m = model("chain7")
    n = m.n
    q, qd, qdd, lam, f = states(n, seed=5, count=BATCH - 1)
    J = analytic(m, (q, qd, qdd, lam, jnp.zeros_like(f)), True, CASES["chain7"][0])["J"]
    for k in range(BATCH):
        pin.computeRNEADerivatives(pm, data, *(np.asarray(a[k]) for a in (q, qd, qdd)))
        M = np.triu(data.M) + np.triu(data.M, 1).T  # Pinocchio fills the upper triangle
        ref = np.concatenate([data.dtau_dq, data.dtau_dv, M], 1)
        assert_close(J[k], ref, "analytic_vs_pinocchio", f"state {k}")


def _mujoco_with_passive_terms(xml: str, seed: int):
    """(MjModel, Model) of an MJCF with random armature, damping, stiffness and spring reference
    on every joint; constraints off, Euler integrator (mjd_inverseFD rejects RK4)."""
    mj = mujoco.MjModel.from_xml_string(xml)
    rng = np.random.default_rng(seed)
    mj.dof_armature[:] = rng.uniform(0.01, 0.5, mj.nv)
    mj.dof_damping[:] = rng.uniform(0.1, 2.0, mj.nv)
    mj.jnt_stiffness[:] = rng.uniform(0.5, 5.0, mj.njnt)
    mj.qpos_spring[:] = rng.uniform(-0.5, 0.5, mj.nq)
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    return mj, lie_opt.from_mujoco(mj)


def _mujoco_inverse_fd(mj, q, qd, qdd, eps=1e-6):
    """d qfrc_inverse / d (qpos, qvel, qacc), (n, 3n), by mjd_inverseFD: its forward differences
    with steps +eps and -eps, averaged (central differences). MuJoCo's outputs are transposed."""
    d = mujoco.MjData(mj)
    d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
    out = []
    for step in (eps, -eps):
        blocks = [np.zeros((mj.nv, mj.nv)) for _ in range(3)]
        mujoco.mjd_inverseFD(mj, d, step, False, *blocks, None, None, None, None)
        out.append(np.concatenate([b.T for b in blocks], 1))
    return 0.5 * (out[0] + out[1])


@pytest.mark.parametrize("name", ["chain7", "tree13"])
def test_first_derivatives_match_mujoco_inverse_fd(name):
    """An external oracle that always runs: MuJoCo's finite-differenced inverse dynamics
    (mjd_inverseFD) against the analytic dtau/dx, on a chain with hinges and slides and on a
    branched tree, with armature, damping and springs on every joint."""
    xml = random_chain_xml(7, seed=7, prismatic_fraction=0.4) if name == "chain7" else branched_tree_xml(seed=1)
    mj, m = _mujoco_with_passive_terms(xml, seed=12)
    assert np.all(np.asarray(m.damping) > 0) and "prismatic" in m.joint_kinds
    q, qd, qdd, lam, f = states(m.n, seed=6, count=BATCH - 1)
    amode, _, what = CASES[name]
    J = analytic(m, (q, qd, qdd, lam, jnp.zeros_like(f)), bool(what), amode)["J"]
    for k in range(BATCH):
        ref = _mujoco_inverse_fd(mj, *(np.asarray(a[k]) for a in (q, qd, qdd)))
        assert_close(J[k], ref, "finite_difference", f"{name} state {k} vs mjd_inverseFD")


@pytest.mark.parametrize("limit, segments", [(0, 0), (0, 100), (100, 0)])  # the ancestor-mask
def test_subtree_sums_add_each_links_descendants(monkeypatch, limit, segments):  # product; the
    """The three forms of the subtree sums on a branched tree, a chain and a forest of two trees,
    against the sum over each link's descendants taken from the model's ancestor lists."""
    from lie_opt._src import derivatives  # cumulative sums per segment; the additions

    monkeypatch.setattr(derivatives, "SUBTREE_ADDITIONS_MAX_LINKS", limit)
    monkeypatch.setattr(derivatives, "SUBTREE_SEGMENT_SUMS_MAX", segments)
    forest = lie_opt.models.rower()
    assert sum(p < 0 for p in forest.parents) >= 2
    for m in (lie_opt.load_mjcf(branched_tree_xml(seed=1)), model("chain7"), forest):
        x = np.random.default_rng(m.n).normal(size=(m.n, 6, 6))
        expected = [sum(x[i] for i in range(m.n) if j in m.ancestors(i)) for j in range(m.n)]
        assert_close(derivatives._subtree_sums(m, jnp.asarray(x)), np.stack(expected),
                     "lie_identity", f"subtree sums, {m.n} links")


@pytest.mark.parametrize("limit", [0, 100])  # dots from the first link; broadcast products
def test_pair_products_in_both_forms_equal_autodiff(monkeypatch, limit):
    """The masked products over pairs of joints as dots and as broadcast products (the two forms
    DENSE_PRODUCTS_MIN_LINKS chooses between): the first derivatives, the contracted Hessian and
    the full tensor of a branched tree with a slide, against autodiff."""
    monkeypatch.setattr(D, "DENSE_PRODUCTS_MIN_LINKS", limit)
    m = model("tree5").replace(damping=jnp.full(5, 0.3))
    q, qd, qdd, lam, f = (a[0] for a in states(m.n, seed=5))

    @jax.jit  # traced here, after the patch
    def both(m, q, qd, qdd, lam, f):
        return [(lie_opt.inverse_dynamics_derivatives(m, q, qd, qdd, f, method=k),
                 lie_opt.inverse_dynamics_contracted_hessian(m, q, qd, qdd, lam, f, method=k),
                 lie_opt.inverse_dynamics_second_derivatives(m, q, qd, qdd, f, method=k))
                for k in ("analytic", "autodiff")]

    (J, H, T), (J_ad, H_ad, T_ad) = both(m, q, qd, qdd, lam, f)
    assert_close(jnp.concatenate(J, 1), jnp.concatenate(J_ad, 1), "analytic_vs_autodiff",
                 f"dtau/dx, limit {limit}")
    assert_close(H, H_ad, "analytic_vs_autodiff", f"lam . d2tau, limit {limit}")
    assert_close(T, T_ad, "analytic_vs_autodiff", f"d2tau, limit {limit}")


@pytest.mark.parametrize("backends", [(jax.default_backend(),), ()])  # gathered; all pairs masked
def test_unit_jets_in_both_pair_forms_equal_autodiff(monkeypatch, backends):
    """The full tensor with the unit jets' per-pair products on the related pairs only and on
    all pairs, masked (the two forms GATHERED_PAIRS_BACKENDS chooses between), on a branched
    tree with a slide and damping and on a forest of two trees, against autodiff."""
    monkeypatch.setattr(D, "GATHERED_PAIRS_BACKENDS", backends)
    for m in (model("tree5").replace(damping=jnp.full(5, 0.3)), lie_opt.models.rower()):
        q, qd, qdd, _, f = (a[0] for a in states(m.n, seed=6))

        @jax.jit  # traced here, after the patch
        def both(m, q, qd, qdd, f):
            return [lie_opt.inverse_dynamics_second_derivatives(m, q, qd, qdd, f, method=k)
                    for k in ("analytic", "autodiff")]

        T, T_ad = both(m, q, qd, qdd, f)
        assert_close(T, T_ad, "analytic_vs_autodiff", f"d2tau, {m.n} links, backends {backends}")


def test_unit_jets_pair_form_follows_the_default_device(monkeypatch):
    """The full tensor's pair products are gathered where JAX's default device is a CPU, also
    where the default backend is another (a CPU chosen with jax.default_device on a GPU host),
    and masked where the default device's platform is not in GATHERED_PAIRS_BACKENDS."""
    m = model("tree5")
    q, qd, qdd = (a[0] for a in states(m.n, seed=2)[:3])

    def gathers() -> int:
        second = lambda *x: lie_opt.inverse_dynamics_second_derivatives(m, *x)
        return str(jax.make_jaxpr(second)(q, qd, qdd)).count(" gather[")

    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert default_platform() == "gpu"
    masked = gathers()
    with jax.default_device(jax.devices("cpu")[0]):
        assert default_platform() == "cpu"
        gathered = gathers()
    with jax.default_device("cpu"):
        assert default_platform() == "cpu"
    assert gathered > masked


@pytest.mark.parametrize("name", ["forest", "single_joint"])
def test_full_tensor_of_a_forest_and_a_single_joint_equals_autodiff(name):
    """The full tensor's closed-form jets where a link's parent twist is the world's: a forest of
    two trees (11 joints) and a single hinge, with a tip wrench, against autodiff."""
    m = lie_opt.models.rower() if name == "forest" else lie_opt.load_mjcf(random_chain_xml(1, seed=0))
    q, qd, qdd, _, f = (a[0] for a in states(m.n, seed=11))

    @jax.jit
    def both(m, q, qd, qdd, f):
        return [lie_opt.inverse_dynamics_second_derivatives(m, q, qd, qdd, f, method=k)
                for k in ("analytic", "autodiff")]

    T, T_ad = both(m, q, qd, qdd, f)
    assert_close(T, T_ad, "analytic_vs_autodiff", f"{name} d2tau")


@given(st.integers(0, 1000), st.integers(2, 5))
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_analytic_derivatives_equal_autodiff_on_random_models(seed, n):
    model = lie_opt.load_mjcf(random_chain_xml(n, seed=seed))
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.normal(size=(3, n))
    lam = rng.normal(size=n)

    @jax.jit  # one compile is ~4x faster than op-by-op dispatch of these recursions
    def both(model, q, qd, qdd, lam):
        return [(lie_opt.inverse_dynamics_derivatives(model, q, qd, qdd, method=m),
                 lie_opt.inverse_dynamics_contracted_hessian(model, q, qd, qdd, lam, method=m))
                for m in ("analytic", "autodiff")]

    (first, hess), (first_ad, hess_ad) = both(model, q, qd, qdd, lam)
    for a, b in zip(first, first_ad):
        assert_close(a, b, "analytic_vs_autodiff", "first derivatives")
    assert_close(hess, hess_ad, "analytic_vs_autodiff", "contracted Hessian")
