"""Replay: a solved motion simulated forward in MuJoCo (or MJX, vmapped over a batch) under its
own optimized torques, open loop, and the tracking error against the planned trajectory.

The simulation starts from the planned state at t = 0 (every joint) and applies, as generalized
forces, the actuator torques, the problem's known applied torques and, when the problem has
constant link wrenches (``f_ext``), their generalized forces at the simulated configuration.
MuJoCo's contacts, joint-limit forces and actuators are switched off (the optimization models
none of them); loop closures stay on as MuJoCo's (soft) equality constraints. Integration is
classical RK4 on a uniform grid, each stage with MuJoCo's forward dynamics under the torques at
that stage's time (fourth order in the step), so the error reported is the model's and the
open-loop drift's rather than the integrator's.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import inverse_dynamics
from .mjcf import result_mjmodel
from .solvers import Result

__all__ = ["Replay", "replay"]

ENGINES = ("mujoco", "mjx")


class Replay(NamedTuple):
    """Simulated against planned motion; with a batch result every field has a leading (B,).

    Attributes:
      times: (S + 1,) simulation times, 0 to T.
      q: (S + 1, n) simulated joint positions (every joint).
      q_planned: (S + 1, n) the planned ones.
      max_error: () max over time and joints of |q - q_planned| (rad or m).
      final_error: () max over joints of |q - q_planned| at T.
    """

    times: np.ndarray
    q: np.ndarray
    q_planned: np.ndarray
    max_error: np.ndarray
    final_error: np.ndarray


def _sim_model(result: Result):
    import mujoco

    mj = result_mjmodel(result, "replay")
    off = mujoco.mjtDisableBit
    mj.opt.disableflags |= int(off.mjDSBL_CONTACT) | int(off.mjDSBL_LIMIT) | int(off.mjDSBL_ACTUATION)
    return mj


_RK4_STEP = 1.0  # dt * (fastest joint-space rate): inside RK4's stability interval (2.78)


def _fastest_rate(mj) -> float:
    """1/s: the fastest decay or oscillation of the joint-space terms at qpos0, damping b and
    stiffness k over the joint's effective inertia m = 1 / (M^-1)_ii: b/m + sqrt(k/m). Large
    damping on light links (URDF arms) makes explicit integration unstable above ~2.8 / rate."""
    import mujoco

    d = mujoco.MjData(mj)
    mujoco.mj_forward(mj, d)
    minv = np.zeros(mj.nv)
    for i in range(mj.nv):
        e = np.zeros(mj.nv)
        e[i] = 1.0
        x = np.zeros(mj.nv)
        mujoco.mj_solveM(mj, d, x.reshape(1, -1), e.reshape(1, -1))
        minv[i] = x[i]
    stiffness = np.asarray(mj.jnt_stiffness)[np.asarray(mj.dof_jntid)]
    return float(np.max(mj.dof_damping * minv + np.sqrt(stiffness * minv)))


def _drive(result: Result, steps: int):
    """(times (S+1,), planned q (S+1, n), qd0 (n,), forces (2S+1, n) on the half-step grid,
    the f_ext forces as a function of q, or None without f_ext)."""
    dyn = result.problem.dynamics
    model = dyn.model
    T = result.duration()
    t = np.linspace(0.0, T, steps + 1)
    plan = result.problem.sample(result.params, t)
    half = result.problem.sample(result.params, np.linspace(0.0, T, 2 * steps + 1))
    S_A = np.zeros((model.n, len(dyn.torque_names)))
    for k, name in enumerate(dyn.torque_names):
        S_A[model.joint_index(name), k] = 1.0
    applied = np.asarray(getattr(dyn, "applied", np.zeros(model.n)), np.float64)
    forces = np.asarray(half["tau"], np.float64) @ S_A.T + applied
    f_ext = getattr(dyn, "f_ext", None)
    zero = jnp.zeros(model.n)

    def wrench_forces(q):
        """Generalized forces of the constant link wrenches at q (ID is affine in them)."""
        return inverse_dynamics(model, q, zero, zero) - inverse_dynamics(model, q, zero, zero, f_ext)

    if f_ext is None:  # nothing to add: the simulation loops call no JAX program per step
        wrench_forces = None

    return t, np.asarray(plan["q_all"], np.float64), np.asarray(plan["qd_all"], np.float64)[0], forces, wrench_forces


def _rk4(accel, q, v, forces, dt):
    """One classical RK4 step of (q, v)' = (v, accel(q, v, f)); forces = (f(t), f(t + dt/2),
    f(t + dt))."""
    f0, fm, f1 = forces
    k1q, k1v = v, accel(q, v, f0)
    k2q, k2v = v + 0.5 * dt * k1v, accel(q + 0.5 * dt * k1q, v + 0.5 * dt * k1v, fm)
    k3q, k3v = v + 0.5 * dt * k2v, accel(q + 0.5 * dt * k2q, v + 0.5 * dt * k2v, fm)
    k4q, k4v = v + dt * k3v, accel(q + dt * k3q, v + dt * k3v, f1)
    return (q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
            v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))


def _replay_mujoco(mj, q0, qd0, forces, wrench_forces, dt) -> np.ndarray:
    import mujoco

    d = mujoco.MjData(mj)
    ext = None if wrench_forces is None else jax.jit(wrench_forces)

    def accel(q, v, f):
        d.qpos[:], d.qvel[:] = q, v
        d.qfrc_applied[:] = f if ext is None else f + np.asarray(ext(jnp.asarray(q)))
        mujoco.mj_forward(mj, d)
        return d.qacc.copy()

    q, v, out = np.array(q0), np.array(qd0), [np.array(q0)]
    for k in range(0, len(forces) - 1, 2):
        q, v = _rk4(accel, q, v, forces[k : k + 3], dt)
        out.append(q)
    return np.array(out)


def _replay_mjx(mj, q0, qd0, forces, wrench_forces, dt):
    """Batched: q0, qd0 (B, n), forces (B, 2S+1, n) -> (B, S + 1, n), one jitted scan vmapped."""
    from mujoco import mjx

    m = mjx.put_model(mj)

    def one(q0, qd0, forces):
        d = mjx.make_data(m)

        def accel(q, v, f):
            applied = f if wrench_forces is None else f + wrench_forces(q)
            return mjx.forward(m, d.replace(qpos=q, qvel=v, qfrc_applied=applied)).qacc

        def step(state, f3):
            q, v = _rk4(accel, *state, f3, dt)
            return (q, v), q

        stages = jnp.stack([forces[:-1:2], forces[1::2], forces[2::2]], axis=1)  # (S, 3, n)
        _, qs = jax.lax.scan(step, (q0, qd0), stages)
        return jnp.concatenate([q0[None], qs])

    return np.asarray(jax.jit(jax.vmap(one))(q0, qd0, forces))


def replay(result: Result, engine: str = "mujoco", *, steps: int | None = None,
           i: int | None = None) -> Replay:
    """Simulate the solved motion under its optimized torques and compare with the plan.

    Args:
      result: a solve's :class:`~lie_opt.Result`, or a batch's (then every member is replayed:
        one vmapped MJX program with ``engine="mjx"``, a loop with "mujoco"); ``i`` picks one.
      engine: "mujoco" (CPU, the C library) or "mjx" (JAX: jit, vmap, GPU).
      steps: integration steps over [0, T]; default 1000, raised where the joints' damping and
        stiffness over their inertia need a shorter step for RK4's stability.
    Returns:
      :class:`Replay` (leading batch axis (B,) for a batch result without ``i``).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    steps = 1000 if steps is None else int(steps)
    if steps < 1:
        raise ValueError(f"steps: must be >= 1, got {steps}")
    batched = np.ndim(result.cost) == 1 and i is None
    members = [result.member(k) for k in range(len(result.cost))] if batched else [result.member(i)]
    runs = []
    mj = _sim_model(members[0])
    rate = _fastest_rate(mj)
    for r in members:
        t, plan, qd0, forces, ext = _drive(r, max(steps, int(np.ceil(r.duration() * rate / _RK4_STEP))))
        runs.append((t, plan, qd0, forces, ext))
    if engine == "mujoco":
        sims = [_replay_mujoco(mj, plan[0], qd0, forces, ext, t[1] - t[0])
                for t, plan, qd0, forces, ext in runs]
    else:
        # One vmapped program per duration (the step is static in it): members of one batch
        # share the model and, unless durations differ, the step.
        sims = [None] * len(runs)
        groups: dict[float, list[int]] = {}
        for k, run in enumerate(runs):
            groups.setdefault(float(run[0][1] - run[0][0]), []).append(k)
        for dt, ks in groups.items():
            out = _replay_mjx(mj, np.stack([runs[k][1][0] for k in ks]), np.stack([runs[k][2] for k in ks]),
                              np.stack([runs[k][3] for k in ks]), runs[ks[0]][4], dt)
            for k, q in zip(ks, out):
                sims[k] = q
    fields = []
    for (t, plan, *_), q in zip(runs, sims):
        err = np.abs(q - plan)
        fields.append(Replay(t, q, plan, err.max(), err[-1].max()))
    if not batched:
        return fields[0]
    return Replay(*(np.stack(f) for f in zip(*fields)))
