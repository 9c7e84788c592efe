"""The robot registry end to end: for every robot of ``lie_opt.robots`` installed here, its joints,
load time, agreement with Pinocchio (URDF robots: rnea and crba on random states, the rigid-body
part), one minimum-effort Newton solve (a reach across 60 % of every joint's range in 1.5 s;
the case study for lie_opt's own models) and its MuJoCo replay (max |q_sim - q_plan|, 1000 RK4
steps, open loop), plus MuJoCo renderings of chosen robots' optima.

    python benchmarks/bench_robots.py --out benchmarks/results/robots_cpu [--render panda rower]
                                      [--only NAME ...]

Writes OUT/robots.json, OUT/robots.md (the README's table) and OUT/NAME.mp4 / NAME.gif; with
``--only`` the rows re-run replace their earlier ones in OUT/robots.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import lie_opt  # noqa: E402


def pinocchio_agreement(name: str, model) -> float | None:
    """Max relative difference of tau and M against Pinocchio over 5 random states (None for MJCF)."""
    if lie_opt.robots.ROBOTS[name].format != "urdf":
        return None
    import pinocchio as pin

    pm = pin.buildModelFromUrdf(str(lie_opt.robots.path(name)))
    pd = pm.createData()
    rigid = model.replace(damping=0 * model.damping, armature=0 * model.armature, stiffness=0 * model.stiffness)
    names = [pm.names[i] for i in range(1, pm.njoints)]
    joints = [pm.joints[names.index(j) + 1] for j in model.joint_names]
    idx = [j.idx_v for j in joints]
    rng, worst = np.random.default_rng(0), 0.0
    for _ in range(5):
        q, qd, qdd = rng.uniform(-1, 1, (3, model.n))
        qp = np.zeros(pm.nq)
        for k, j in enumerate(joints):
            qp[j.idx_q : j.idx_q + j.nq] = (np.cos(q[k]), np.sin(q[k])) if j.nq == 2 else q[k]
        vp, ap = np.zeros(pm.nv), np.zeros(pm.nv)
        vp[idx], ap[idx] = qd, qdd
        tau_p = pin.rnea(pm, pd, qp, vp, ap)[idx]
        Mp = pin.crba(pm, pd, qp)
        Mp = (np.triu(Mp) + np.triu(Mp, 1).T)[np.ix_(idx, idx)]
        for ours, ref in ((lie_opt.inverse_dynamics(rigid, q, qd, qdd), tau_p), (lie_opt.mass_matrix(rigid, q), Mp)):
            worst = max(worst, float(np.max(np.abs(np.asarray(ours) - ref)) / max(1.0, np.max(np.abs(ref)))))
    return worst


def reach_problem(name: str, model):
    """The case study for lie_opt's models, else a reach across 60 % of each joint's range
    (+-0.5 rad about 0 for unlimited joints) in 1.5 s with soft joint limits."""
    if name in lie_opt.models.CASE_STUDIES:
        cs = lie_opt.models.case_study(name)
        return lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                        cs["num_control_points"], **cs["closed_kwargs"])
    rng = np.asarray(model.joint_range)
    finite = np.isfinite(rng).all(1)
    mid = np.where(finite, rng.mean(1), 0.0)
    half = np.where(finite, 0.5 * (rng[:, 1] - rng[:, 0]), 1 / 0.6)
    return lie_opt.MinEffortProblem(model, mid - 0.3 * half, mid + 0.3 * half, 1.5, 8,
                                    joint_limits=bool(finite.any()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--render", nargs="*", default=["panda", "rower"], help="robots to render (MP4 and GIF)")
    ap.add_argument("--only", nargs="*", help="these robots only")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.only or lie_opt.robots.list():
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = lie_opt.robots.load(name)
        load_s = time.perf_counter() - t0
        agreement = pinocchio_agreement(name, model)
        problem = reach_problem(name, model)
        t0 = time.perf_counter()
        r = jax.block_until_ready(lie_opt.solve(problem, "newton", max_iter=100, throw=False))
        first_s = time.perf_counter() - t0
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(lie_opt.solve(problem, "newton", max_iter=100, throw=False))
            walls.append(time.perf_counter() - t0)
        row = dict(robot=name, format=lie_opt.robots.ROBOTS[name].format, joints=model.n,
                   coordinates=problem.num_coordinates, load_s=round(load_s, 3), pinocchio_rel_err=agreement,
                   status=lie_opt.Status(int(r.status)).name, iterations=int(r.iterations), cost=float(r.cost),
                   first_solve_s=round(first_s, 2), solve_s=round(min(walls), 4))
        row["replay_max_error"] = float(lie_opt.replay(r, steps=1000).max_error)
        if name in args.render:
            lie_opt.render.render(r, args.out / f"{name}.mp4")
            lie_opt.render.render(r, args.out / f"{name}.gif", width=320, height=240, fps=15)
        rows.append(row)
        print(json.dumps(row), flush=True)
    meta = dict(command=" ".join([os.path.basename(sys.executable), *sys.argv]), machine=lie_opt.machine_info(),
                when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
    old = args.out / "robots.json"
    if args.only and old.is_file():  # re-run rows replace their old ones; the rest are kept
        done = {r["robot"]: r for r in json.loads(old.read_text())["robots"]}
        done.update({r["robot"]: dict(r, when=meta["when"]) for r in rows})
        rows = [done[name] for name in lie_opt.robots.list() if name in done]
        meta["command"] += " (merged into the earlier rows)"
    old.write_text(json.dumps(dict(meta=meta, robots=rows), indent=2))
    lines = ["| robot | format | joints | load | ID and M vs Pinocchio | Newton solve | iterations | first solve (compile incl.) | solve | MuJoCo replay error |",
             "| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        pin_err = "-" if r["pinocchio_rel_err"] is None else f"{r['pinocchio_rel_err']:.1e}"
        lines.append(f"| {r['robot']} | {r['format']} | {r['joints']} | {r['load_s']:.2f} s | {pin_err} | {r['status']} "
                     f"| {r['iterations']} | {r['first_solve_s']:.1f} s | {r['solve_s'] * 1e3:.0f} ms "
                     f"| {r['replay_max_error']:.1e} |")
    (args.out / "robots.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
