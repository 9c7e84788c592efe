"""The ``lie-opt`` command (also ``python -m lie_opt``): the paper's case studies, and motions
of any model.

    lie-opt list                 the case studies
    lie-opt robots               the offline robot registry (lie_opt.robots)
    lie-opt run CASE [--method newton|bfgs|steepest_descent|all] [--derivatives analytic|autodiff]
                     [--max-iter N] [--out DIR] [--no-figures]
    lie-opt solve MODEL --start Q --goal Q --duration T [--control-points K] [--no-limits] [...]

``run`` builds the case's :class:`~lie_opt.MinEffortProblem` from
:func:`lie_opt.models.case_study`; ``solve`` builds one from MODEL (a registry name, an MJCF or
a URDF path), start and goal (numbers, a keyframe name or "zero") and a duration, with the
model's joint ranges as soft limits unless ``--no-limits``. Both solve with each method (printing
a per-iteration table), print a summary and write into ``--out`` (default ``results/CASE`` or
``results/MODEL``):

    METHOD.npz              params, times, q, qd, qdd, tau, q_all (every joint; closed chains),
                            history_cost, history_grad_norm, history_step (iterations 0..k),
                            cost, grad_norm, status, iterations
    summary.json            per method: iterations, status, cost, |grad|, timings; the XLA
                            options the programs were compiled with (null: XLA's own, e.g.
                            off the CPU) and XLA_FLAGS; the machine
    METHOD_trajectory.png   joint values and torques over time (dashed: the initial guess)
    convergence.png         |grad J| and J - J* per iteration (when several methods ran)
    motion.png, motion.gif  the best method's motion over the initial guess's (stick figures)
    rendered.mp4, .gif      the same, rendered by MuJoCo (headless: MUJOCO_GL=egl by default
                            when there is no display)

Timing: each method's solve program is compiled (or loaded from the cache), then run
``--repeats`` times (default 1): "1st solve" in the summary is the time until the first solve
returned (compilation included), "wall" the best solve's own time (with one run, the program's
first, its one-time start-up included). A command compiles for a fast start (``--fast-compile``,
the default: on a CPU a quarter to a third of the compile time, the solve 2.5-4x slower);
``--optimize`` compiles as the library's ``solve`` does: ``--optimize --repeats 3`` for a warm
time of the library's program.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from .machine import machine_info

METHODS = ("newton", "bfgs", "steepest_descent")
DEFAULT_MAX_ITER = {"newton": 200, "bfgs": 200, "steepest_descent": 300}


# ----------------------------------------------------------------------------- case studies
def _case_names() -> tuple[str, ...]:
    from ..models import CASE_STUDIES

    return tuple(CASE_STUDIES)


def _load_case(name: str) -> dict:
    """``lie_opt.models.case_study(name)``: model, start, goal, duration, num_control_points,
    closed_kwargs; an unknown name exits with the list of cases."""
    from .. import models

    names = _case_names()
    if name not in names:
        raise SystemExit(
            f"lie-opt: unknown case {name!r}; available cases: {', '.join(names)} "
            "(see `lie-opt list`)"
        )
    return models.case_study(name)


# ----------------------------------------------------------------------------- machine
# ----------------------------------------------------------------------------- commands
def _cmd_list(args) -> int:
    names = _case_names()
    if not names:
        print("no case studies available")
        return 0
    for name in names:
        try:
            c = _load_case(name)
            print(f"{name:14s} {c['model']!r}, duration {float(c['duration']):g} s, "
                  f"{int(c['num_control_points'])} control points")
        except Exception as e:  # list what is there even if one case is broken
            print(f"{name:14s} (cannot load: {type(e).__name__}: {e})")
    return 0


def _cmd_robots(args) -> int:
    from . import robots

    here = set(robots.robot_names())
    for name, r in robots.ROBOTS.items():
        where = str(robots.robot_path(name)) if name in here else f"not installed (pip install {r.package})"
        print(f"{name:16s} {r.format:4s} {r.description}; {where}")
    return 0


def _run_one(problem, method, derivatives, max_iter, repeats=1):
    """Compile (or load) the solve program, solve with it ``repeats`` times and print the first
    solve's iteration table. Returns (result, seconds until the program was ready plus the first
    solve, best solve seconds)."""
    import jax

    from .solvers import compiled_solve, print_history
    from .status import Status

    print(f"\n== {method} ({derivatives} derivatives, max_iter {max_iter}) ==", flush=True)
    t0 = time.perf_counter()
    run = compiled_solve(problem, method, derivatives, max_iter=max_iter)
    ready_s = time.perf_counter() - t0
    walls, r = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = jax.block_until_ready(run())
        walls.append(time.perf_counter() - t0)
    print_history(r)
    print(f"{Status(int(r.status)).name} after {int(r.iterations)} iterations; program ready in "
          f"{ready_s:.1f} s (compiled, or loaded from the cache); "
          f"the solve {_runs(repeats)}: {min(walls) * 1e3:.1f} ms", flush=True)
    return r, ready_s + walls[0], min(walls)


def _runs(repeats: int) -> str:
    """What the reported solve time is: the program's first run (its one-time start-up
    included: 40 ms for the two-link program, up to 0.25-0.45 s for the rower's) or the best of
    several."""
    return f"(best of {repeats} runs)" if repeats > 1 else "(its first run, start-up included)"


def _save_npz(path, res, T, num=201):
    import numpy as np

    t = np.linspace(0.0, T, num)
    s = res.sample(t)
    k = int(res.iterations)
    np.savez(
        path, params=np.asarray(res.params), times=t, q=s["q"], qd=s["qd"], qdd=s["qdd"],
        tau=s["tau"], q_all=s["q_all"],
        **{f"history_{key}": np.asarray(v)[: k + 1] for key, v in res.history._asdict().items()},
        cost=float(res.cost), grad_norm=float(res.grad_norm), status=int(res.status),
        iterations=k,
    )


# A command solves one problem once, so it asks for the walk that compiles fastest: beyond this
# many links the tree walks are traced as lax.scan (20-50 % less compile time for one solve, the
# same run time: benchmarks/results/tree_walk_cpu/). Library calls keep the model's own walk.
SCAN_BEYOND = 5


def one_off(model):
    """The model with its tree walks as ``lax.scan`` beyond SCAN_BEYOND links (if "auto")."""
    return model.replace(tree_walk="scan") if model.tree_walk == "auto" and model.n > SCAN_BEYOND else model


def _cmd_run(args) -> int:
    from .problem import MinEffortProblem

    case = _load_case(args.case)
    problem = MinEffortProblem(one_off(case["model"]), case["start"], case["goal"], case["duration"],
                               int(case["num_control_points"]), **case["closed_kwargs"])
    return _solve_and_save(args.case, problem, args, dict(case=args.case))


def _load_model(spec: str):
    """A registry name (``lie_opt.robots``) or a path to an MJCF (.xml) or URDF (.urdf) file."""
    from . import robots
    from .mjcf import load_mjcf, load_urdf

    if spec in robots.ROBOTS:
        return robots.load(spec)
    if os.path.isfile(spec):
        try:
            return load_urdf(spec) if spec.lower().endswith(".urdf") else load_mjcf(spec)
        except ValueError as e:  # not a model file, or one MuJoCo cannot compile
            raise SystemExit(f"lie-opt: MODEL {spec!r}: {e}") from None
    raise SystemExit(f"lie-opt: MODEL {spec!r} is neither a robot of the registry "
                     f"({', '.join(robots.robot_names())}) nor an MJCF/URDF file")


def _coordinates(model, names: tuple[str, ...], value: str, what: str):
    """The coordinates ``names`` from ``value``: numbers (comma or space separated), "zero", or
    the name of one of the model's MuJoCo keyframes."""
    import numpy as np

    text = value.replace(",", " ").split()
    try:
        numbers = np.array([float(v) for v in text])
    except ValueError:
        numbers = None
    if numbers is not None:
        if numbers.shape != (len(names),):
            raise SystemExit(f"lie-opt: {what}: expected {len(names)} numbers ({', '.join(names)}), "
                             f"got {numbers.size}")
        return numbers
    if value == "zero":
        return np.zeros(len(names))
    keys = {}
    if model.source is not None:
        import mujoco

        mj = model.source.mjmodel()
        keys = {mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_KEY, k): mj.key_qpos[k] for k in range(mj.nkey)}
    if value not in keys:
        raise SystemExit(f"lie-opt: {what}: {value!r} is neither {len(names)} numbers nor a keyframe "
                         f"(keyframes: {', '.join(k for k in keys if k) or 'none'}; or 'zero')")
    return np.array([keys[value][model.joint_index(j)] for j in names])


def _cmd_solve(args) -> int:
    import numpy as np

    from .problem import MinEffortProblem

    model = one_off(_load_model(args.model))
    if not args.duration > 0:
        raise SystemExit(f"lie-opt: --duration must be > 0, got {args.duration}")
    limited = bool(np.any(np.isfinite(np.asarray(model.joint_range))))
    names = _coordinate_names(model)
    start = _coordinates(model, names, args.start, "--start")
    goal = _coordinates(model, names, args.goal, "--goal")
    try:
        problem = MinEffortProblem(model, start, goal, args.duration, args.control_points,
                                   joint_limits=limited and not args.no_limits)
    except ValueError as e:
        raise SystemExit(f"lie-opt: {e}") from None
    label = os.path.splitext(os.path.basename(args.model))[0]
    return _solve_and_save(label, problem, args, dict(
        model=args.model, start=start.tolist(), goal=goal.tolist(),
        joint_limits=limited and not args.no_limits))


def _coordinate_names(model) -> tuple[str, ...]:
    """The optimized coordinates: every joint, or a closed chain's independent joints."""
    from .closed_dynamics import ClosedChainDynamics
    from .tree_dynamics import TreeDynamics

    return (ClosedChainDynamics(model) if model.is_closed else TreeDynamics(model)).coordinate_names


def _solve_and_save(label: str, problem, args, info: dict) -> int:
    """Solve ``problem`` with ``args.method`` (or all), print the summary, write npz, json and
    figures into ``args.out`` (default results/LABEL); 0 if every cost is finite."""
    import numpy as np

    from . import cache
    from .status import Status

    methods = METHODS if args.method == "all" else (args.method,)
    out = os.path.join("results", label) if args.out is None else os.fspath(args.out)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:  # e.g. a file of that name
        raise SystemExit(f"lie-opt: --out {out!r}: cannot make that folder ({e.strerror})") from None
    T = float(problem.duration)
    print(f"{label}: {problem.dynamics.model!r}, {problem.num_coordinates} coordinates, "
          f"{problem.num_params} parameters, T = {T:g} s; output in {out}")

    results, rows = {}, {}
    for method in methods:
        max_iter = args.max_iter or DEFAULT_MAX_ITER[method]
        r, first_s, wall_s = _run_one(problem, method, args.derivatives, max_iter, args.repeats)
        results[method] = r
        st = Status(int(r.status))
        rows[method] = dict(
            iterations=int(r.iterations), status=st.name, converged=bool(r.converged),
            message=r.message(), cost=float(r.cost), grad_norm=float(r.grad_norm),
            max_iter=max_iter, derivatives=args.derivatives, first_solve_s=round(first_s, 3),
            wall_s=round(wall_s, 6),
        )
        _save_npz(os.path.join(out, f"{method}.npz"), r, r.duration())

    print(f"\n{'method':18s} {'iterations':>10s}  {'status':18s} {'final cost':>18s} "
          f"{'|grad|':>10s} {'1st solve':>9s} {'wall':>10s}")
    for method, row in rows.items():
        print(f"{method:18s} {row['iterations']:10d}  {row['status']:18s} {row['cost']:18.10f} "
              f"{row['grad_norm']:10.3e} {row['first_solve_s']:8.1f}s {row['wall_s'] * 1e3:8.1f}ms")
    print(f"(1st solve: compilation included; wall: the solve alone {_runs(args.repeats)})")

    converged = [m for m in methods if rows[m]["converged"]]
    best = min(converged or methods, key=lambda m: rows[m]["cost"])
    figures = {} if args.no_figures else _figures(label, results, rows, best, out)
    summary = dict(
        **info, duration=T, num_control_points=int(problem.spline.num_control_points),
        num_params=problem.num_params,
        # Every method starts from the straight-line guess: history[0] is its cost.
        initial_cost=float(results[best].history.cost[0]), best_method=best, methods=rows,
        files=dict(npz={m: f"{m}.npz" for m in methods},
                   figures={k: os.path.basename(v) for k, v in figures.items()}),
        xla_options=cache.compiler_options(), xla_flags=os.environ.get("XLA_FLAGS"),
        machine=machine_info(),
    )
    _write_json(os.path.join(out, "summary.json"), summary)
    print(f"wrote {out}/summary.json and " + ", ".join(f"{m}.npz" for m in methods))
    return 0 if all(np.isfinite(row["cost"]) for row in rows.values()) else 1


def _write_json(path: str, obj) -> None:
    """``obj`` as strict JSON (non-finite floats as null) into ``path``."""
    with open(path, "w") as f:
        json.dump(_json_safe(obj), f, indent=2, allow_nan=False)


def _json_safe(obj):
    """``obj`` with every non-finite float (a failed solve's NaN cost) replaced by None."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _rendered(result, out: str) -> dict:
    """MuJoCo renderings of the motion (optimum solid, initial guess as a ghost) as MP4 and GIF;
    {} with a note when this machine has no OpenGL context or no video encoder."""
    from . import render

    try:
        frames = render.render_frames(result, num_frames=max(2, int(round(result.duration() * 30)) + 1))
    except Exception as e:  # noqa: BLE001 - a figure, not the result: say why and go on
        print(f"rendering skipped: {type(e).__name__}: {e}")
        return {}
    files = {"rendered_gif": render.write_video(frames[:, ::2, ::2], os.path.join(out, "rendered.gif"), fps=30)}
    try:
        files["rendered_mp4"] = render.write_video(frames, os.path.join(out, "rendered.mp4"), fps=30)
    except ValueError as e:  # PyAV missing
        print(f"MP4 skipped: {e}")
    return files


def _figures(label: str, results: dict, rows: dict, best: str, out: str) -> dict:
    """The PNG and GIF figures of ``results`` in ``out``: {name: path}."""
    from . import plot

    figures = {}
    for method, r in results.items():
        title = (f"{label}, {method}: cost {float(r.cost):.6g} "
                 f"({rows[method]['status'].lower()}; dashed: initial guess)")
        figures[f"{method}_trajectory"] = plot.save(
            plot.trajectory_figure(r, title=title), os.path.join(out, f"{method}_trajectory.png"))
    if len(results) > 1:
        figures["convergence"] = plot.save(
            plot.convergence_figure(results, title=f"{label}: convergence"),
            os.path.join(out, "convergence.png"))
    figures["motion"] = plot.save(
        plot.motion_figure(results[best], title=f"{label}, {best}: optimum (blue) vs initial guess (grey)"),
        os.path.join(out, "motion.png"))
    figures["animation"] = plot.animate(
        results[best], os.path.join(out, "motion.gif"), title=f"{label}, {best} (blue) vs initial guess (grey)")
    figures.update(_rendered(results[best], out))
    print("figures: " + ", ".join(sorted(os.path.basename(v) for v in figures.values())))
    return figures


# ----------------------------------------------------------------------------- entry point
def _parser() -> argparse.ArgumentParser:
    from .. import __version__

    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = argparse.ArgumentParser(
        prog="lie-opt", formatter_class=fmt,
        description="Minimum-effort movement optimization (Lee et al., IEEE T-RO 2005) in JAX.")
    p.add_argument("--version", action="version", version=f"lie-opt {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the case studies", formatter_class=fmt)
    r = sub.add_parser("run", help="solve a case study, save results and figures", formatter_class=fmt)
    r.add_argument("case", help="a case study name (see `lie-opt list`)")
    v = sub.add_parser("solve", formatter_class=fmt,
                       help="solve a motion of any model (a registry robot, an MJCF or a URDF file)")
    v.add_argument("model", help="a robot name (see `lie-opt robots`) or an MJCF (.xml) / URDF (.urdf) path")
    v.add_argument("--start", required=True,
                   help="start coordinates: numbers (comma or space separated), a keyframe name, or 'zero'")
    v.add_argument("--goal", required=True, help="goal coordinates, as --start")
    v.add_argument("--duration", type=float, required=True, help="motion duration in seconds")
    v.add_argument("--control-points", type=int, default=8, help="B-spline control points per coordinate")
    v.add_argument("--no-limits", action="store_true",
                   help="ignore the model's joint ranges (by default a soft penalty keeps declared ranges)")
    for c in (r, v):
        c.add_argument("--method", choices=METHODS + ("all",), default="all",
                       help="optimizer, or all three (draws the convergence figure)")
        c.add_argument("--derivatives", choices=("analytic", "autodiff"), default="analytic",
                       help="torque derivatives: recursive analytic passes or JAX autodiff")
        c.add_argument("--max-iter", type=int, default=None,
                       help="iteration limit for every method (None: newton 200, bfgs 200, "
                            "steepest_descent 300)")
        c.add_argument("--out", default=None, help="output directory (None: results/CASE or results/MODEL)")
        c.add_argument("--no-figures", action="store_true", help="skip the PNG and GIF figures")
        c.add_argument("--repeats", type=int, default=1,
                       help="timed solves of each compiled program (wall: their best; with "
                            "--optimize for the library's own program)")
        c.add_argument("--no-cache", action="store_true",
                       help="do not use the persistent compilation cache ($LIE_OPT_CACHE_DIR, else "
                            "~/.cache/lie_opt/jax; LIE_OPT_NO_CACHE=1 turns it off too)")
        c.set_defaults(optimize=False)  # before the two flags, whose help then names no default
        level = c.add_mutually_exclusive_group()
        level.add_argument("--fast-compile", dest="optimize", action="store_false",
                           default=argparse.SUPPRESS,
                           help="(the default) compile for a fast start: on a CPU, LLVM's "
                                "optimization level 0 without XLA's while-loop passes (what "
                                "LIE_OPT_FAST_COMPILE=1 gives library code; the command sets it "
                                "itself); a quarter to a third of the compile time, the solve "
                                "2.5-4x slower")
        level.add_argument("--optimize", dest="optimize", action="store_true",
                           default=argparse.SUPPRESS,
                           help="compile at XLA's full optimization level (as the library's solve "
                                "does): for timing solves (--repeats)")
    sub.add_parser("robots", help="list the robots of the offline registry", formatter_class=fmt)
    return p


def main(argv=None) -> int:
    """Entry point of ``lie-opt``; ``argv`` defaults to ``sys.argv[1:]`` (path-likes allowed)."""
    import jax

    jax.config.update("jax_enable_x64", True)  # float64 throughout
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (before mujoco loads)
    argv = sys.argv[1:] if argv is None else [os.fspath(a) for a in argv]
    args = _parser().parse_args(argv)
    if args.command == "list":
        return _cmd_list(args)
    if args.command == "robots":
        return _cmd_robots(args)
    if args.max_iter is not None and args.max_iter < 1:
        raise SystemExit(f"lie-opt: --max-iter must be >= 1, got {args.max_iter}")
    if args.repeats < 1:
        raise SystemExit(f"lie-opt: --repeats must be >= 1, got {args.repeats}")
    print("compiling at XLA's full optimization level (--optimize)" if args.optimize
          else "compiling for a fast start (--optimize: as the library does, for timing)")
    if not args.no_cache:
        from .cache import enable_compilation_cache

        folder = enable_compilation_cache()
        if folder is not None:
            print(f"compilation cache: {folder}")
    previous = os.environ.get("LIE_OPT_FAST_COMPILE")
    # For this command only (main may be called from Python): a command solves once, so its
    # compile time outweighs a slower solve.
    os.environ["LIE_OPT_FAST_COMPILE"] = "0" if args.optimize else "1"
    try:
        return _cmd_run(args) if args.command == "run" else _cmd_solve(args)
    finally:
        if previous is None:
            os.environ.pop("LIE_OPT_FAST_COMPILE", None)
        else:
            os.environ["LIE_OPT_FAST_COMPILE"] = previous


def console() -> None:
    """The ``lie-opt`` executable (and ``python -m lie_opt``): :func:`main`, then the process
    ends without tearing the interpreter down, which would spend 0.2-0.4 s freeing JAX's
    executables and buffers that the OS reclaims at once. Every output file is written and
    closed by then; stdout and stderr are flushed first. Errors (SystemExit, exceptions) leave
    the usual way, and so does every exit under a profiler or tracer (cProfile, coverage),
    whose results are written at interpreter exit."""
    code = main()
    if sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    console()
