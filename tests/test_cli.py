"""Tests for the `lie-opt` command line (cli.py): one Newton run of the two-link case end to
end writes its tables, results and figures, and `solve` of the same motion (registry name,
keyframes) gives the same optimum; `list` and `robots` name what is there; bad arguments are
clear errors."""

import json

import numpy as np
import pytest

from lie_opt._src import cli


def test_run_two_link_newton_writes_results(tmp_path, capsys):
    assert cli.main(["run", "two_link", "--method", "newton", "--out", tmp_path]) == 0
    out = capsys.readouterr().out
    assert "iter" in out and "|grad|" in out  # the per-iteration table was printed

    for name in ("newton.npz", "summary.json", "newton_trajectory.png", "motion.png", "motion.gif",
                 "rendered.mp4", "rendered.gif"):
        assert (tmp_path / name).stat().st_size > 0, name
    summary = json.loads((tmp_path / "summary.json").read_text())
    row = summary["methods"]["newton"]
    assert row["status"] == "CONVERGED" and row["converged"]
    assert 0 < row["iterations"] < 200
    assert summary["best_method"] == "newton"
    if summary["machine"]["device"].startswith("cpu"):  # the command's fast-compile options
        assert summary["xla_options"]["xla_backend_optimization_level"] == 0

    data = np.load(tmp_path / "newton.npz")
    for key in ("params", "times", "q", "qd", "qdd", "tau", "history_cost", "history_grad_norm"):
        assert key in data.files, key
    assert data["q"].shape == data["tau"].shape == (data["times"].shape[0], 2)
    assert data["history_cost"].shape == (row["iterations"] + 1,)
    np.testing.assert_allclose(data["q"][0], [-np.pi / 2, 0.0], atol=1e-12)  # the start pose
    np.testing.assert_allclose(data["q"][-1], [np.pi / 2, 0.0], atol=1e-12)  # the goal pose
    assert data["history_cost"][-1] == pytest.approx(row["cost"], rel=1e-12)
    assert row["cost"] < data["history_cost"][0]
    assert "\n    0  " in out  # the table starts at iteration 0 (the initial cost)

    # The same motion through `solve`: registry name, keyframe names, the case's spline.
    other = tmp_path / "solve"
    assert cli.main(["solve", "two_link", "--start", "start", "--goal", "goal", "--duration", "1",
                     "--control-points", "9", "--method", "newton", "--no-figures", "--out", other]) == 0
    solved = json.loads((other / "summary.json").read_text())
    assert solved["start"] == [-np.pi / 2, 0.0] and solved["goal"] == [np.pi / 2, 0.0]
    assert solved["methods"]["newton"]["cost"] == pytest.approx(row["cost"], rel=1e-12)
    np.testing.assert_array_equal(np.load(other / "newton.npz")["params"], data["params"])


@pytest.mark.parametrize("command", [["run", "two_link"],
                                     ["solve", "two_link", "--start", "start", "--goal", "goal",
                                      "--duration", "1"]])
def test_a_command_compiles_fast_unless_told_to_optimize(tmp_path, monkeypatch, command):
    """A command compiles with lie_opt's fast-compile options (on a CPU) by default and with
    --fast-compile, with its full options under --optimize, whatever LIE_OPT_FAST_COMPILE says;
    the caller's variable is as before afterwards, also when the command raises."""
    import os

    import jax

    import lie_opt

    monkeypatch.delenv("LIE_OPT_FAST_COMPILE", raising=False)
    seen = []
    record = lambda args: seen.append(lie_opt.compiler_options()) or 0
    monkeypatch.setattr(cli, "_cmd_run", record)
    monkeypatch.setattr(cli, "_cmd_solve", record)
    assert cli.main([*command, "--no-cache", "--out", tmp_path]) == 0
    assert cli.main([*command, "--no-cache", "--fast-compile", "--out", tmp_path]) == 0
    assert "LIE_OPT_FAST_COMPILE" not in os.environ
    monkeypatch.setenv("LIE_OPT_FAST_COMPILE", "1")  # a caller's own value is restored too
    assert cli.main([*command, "--no-cache", "--optimize", "--out", tmp_path]) == 0
    assert os.environ["LIE_OPT_FAST_COMPILE"] == "1"
    with pytest.raises(SystemExit):  # one or the other
        cli.main([*command, "--no-cache", "--optimize", "--fast-compile", "--out", tmp_path])

    def fail(args):
        raise RuntimeError("the command failed")

    monkeypatch.setattr(cli, "_cmd_run", fail)
    monkeypatch.setattr(cli, "_cmd_solve", fail)
    with pytest.raises(RuntimeError):
        cli.main([*command, "--no-cache", "--out", tmp_path])
    assert os.environ["LIE_OPT_FAST_COMPILE"] == "1"
    monkeypatch.delenv("LIE_OPT_FAST_COMPILE")
    with pytest.raises(RuntimeError):
        cli.main([*command, "--no-cache", "--out", tmp_path])
    assert "LIE_OPT_FAST_COMPILE" not in os.environ
    if jax.default_backend() == "cpu":
        assert seen[0]["xla_backend_optimization_level"] == 0 == seen[1]["xla_backend_optimization_level"]
        assert "while-loop-invariant-code-motion" in seen[0]["xla_disable_hlo_passes"]
        assert seen[2] == {"xla_cpu_use_fusion_emitters": False}


def test_list_names_the_case_studies(capsys):
    assert cli.main(["list"]) == 0
    assert "two_link" in capsys.readouterr().out


def test_the_executable_flushes_its_output_and_keeps_exit_codes():
    """``python -m lie_opt`` ends without interpreter teardown: what it printed into a pipe
    (block-buffered) arrives whole and a clean run exits 0; an error (SystemExit) still exits
    non-zero with its message."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # buffered, as usual
    run = lambda *argv: subprocess.run([sys.executable, "-m", "lie_opt", *argv], capture_output=True,
                                       text=True, timeout=300, env=env)
    listed = run("list")
    assert listed.returncode == 0, listed.stderr[-2000:]
    assert [line.split()[0] for line in listed.stdout.splitlines()] == list(cli._case_names())
    bad = run("run", "no_such_case")
    assert bad.returncode != 0 and "unknown case 'no_such_case'" in bad.stderr


def test_unknown_case_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["run", "no_such_case", "--out", tmp_path])
    assert "unknown case 'no_such_case'" in str(e.value)
    assert "two_link" in str(e.value)  # it says what is available


def test_robots_lists_the_registry(capsys):
    assert cli.main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "panda" in out and "ur5" in out and "two_link" in out


@pytest.mark.parametrize("argv, message", [
    (["solve", "no_such_robot", "--start", "0 0", "--goal", "0 0", "--duration", "1"],
     "MODEL 'no_such_robot' is neither a robot of the registry"),
    (["solve", "two_link", "--start", "0", "--goal", "0 0", "--duration", "1"],
     "--start: expected 2 numbers (shoulder, elbow), got 1"),
    (["solve", "two_link", "--start", "home", "--goal", "0 0", "--duration", "1"],
     "--start: 'home' is neither 2 numbers nor a keyframe (keyframes: start, goal; or 'zero')"),
    (["solve", "two_link", "--start", "zero", "--goal", "goal", "--duration", "-1"],
     "--duration must be > 0, got -1.0"),
    (["solve", "two_link", "--start", "zero", "--goal", "goal", "--duration", "1", "--control-points", "3"],
     "num_control_points"),
    (["solve", "two_link", "--start", "zero", "--goal", "goal", "--duration", "1", "--repeats", "0"],
     "--repeats must be >= 1, got 0"),
], ids=["unknown_model", "count", "keyframe", "duration", "control_points", "repeats"])
def test_solve_bad_arguments_are_clear_errors(tmp_path, argv, message):
    with pytest.raises(SystemExit) as e:
        cli.main([*argv, "--out", tmp_path])
    assert message in str(e.value)


def test_output_and_model_file_errors_are_one_line(tmp_path):
    """An --out that is a file and a MODEL file that is no model exit with one "lie-opt: ..."
    line naming them (before anything compiles)."""
    taken = tmp_path / "taken"
    taken.write_text("")
    solve = ["solve", "two_link", "--start", "zero", "--goal", "goal", "--duration", "1"]
    with pytest.raises(SystemExit) as e:
        cli.main([*solve, "--out", taken])
    assert str(e.value).startswith(f"lie-opt: --out '{taken}': cannot make that folder")
    junk = tmp_path / "junk.xml"
    junk.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(SystemExit) as e:
        cli.main(["solve", junk, "--start", "0", "--goal", "1", "--duration", "1", "--out", tmp_path])
    assert str(e.value).startswith(f"lie-opt: MODEL '{junk}': ") and "MJCF" in str(e.value)


def test_summary_is_strict_json_with_nan_as_null(tmp_path):
    """A failed solve's NaN cost is written as null: summary.json stays strict JSON."""
    summary = dict(cost=float("nan"), methods={"newton": dict(cost=float("inf"), iterations=3)},
                   costs=[1.5, float("-inf")], name="x")
    path = tmp_path / "summary.json"
    cli._write_json(str(path), summary)

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    assert json.loads(path.read_text(), parse_constant=refuse) == dict(
        cost=None, methods={"newton": dict(cost=None, iterations=3)}, costs=[1.5, None], name="x")


def test_commands_trace_the_walks_of_larger_models_as_scans():
    """A command solves once, so models beyond SCAN_BEYOND links get scanned walks (faster to
    compile); smaller models and a walk the model asks for are left as they are."""
    import lie_opt
    from lie_opt.models.generators import random_chain_xml

    SCAN_BEYOND, one_off = cli.SCAN_BEYOND, cli.one_off
    small = lie_opt.load_mjcf(random_chain_xml(SCAN_BEYOND, seed=0))
    large = lie_opt.load_mjcf(random_chain_xml(SCAN_BEYOND + 1, seed=0))
    assert one_off(small).tree_walk == "auto"
    assert one_off(large).tree_walk == "scan"
    assert one_off(large.replace(tree_walk="loop")).tree_walk == "loop"
