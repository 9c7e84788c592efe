"""Tests for the `lie-opt` command line (cli.py): one Newton run of the two-link case end to
end writes its tables, results and figures; `list` names the case studies; an unknown case is a
clear error."""

import json

import numpy as np
import pytest

from lie_opt._src import cli


def test_run_two_link_newton_writes_results(tmp_path, capsys):
    assert cli.main(["run", "two_link", "--method", "newton", "--out", tmp_path]) == 0
    out = capsys.readouterr().out
    assert "iter" in out and "|grad|" in out  # the per-iteration table was printed

    for name in ("newton.npz", "summary.json", "newton_trajectory.png", "motion.png", "motion.gif"):
        assert (tmp_path / name).stat().st_size > 0, name
    summary = json.loads((tmp_path / "summary.json").read_text())
    row = summary["methods"]["newton"]
    assert row["status"] == "CONVERGED" and row["converged"]
    assert 0 < row["iterations"] < 200
    assert summary["best_method"] == "newton"

    data = np.load(tmp_path / "newton.npz")
    for key in ("params", "times", "q", "qd", "qdd", "tau", "history_cost", "history_grad_norm"):
        assert key in data.files, key
    assert data["q"].shape == data["tau"].shape == (data["times"].shape[0], 2)
    assert data["history_cost"].shape == (row["iterations"] + 1,)
    np.testing.assert_allclose(data["q"][0], [-np.pi / 2, 0.0], atol=1e-12)  # the start pose
    np.testing.assert_allclose(data["q"][-1], [np.pi / 2, 0.0], atol=1e-12)  # the goal pose
    assert data["history_cost"][-1] == pytest.approx(row["cost"], rel=1e-12)
    assert row["cost"] < data["history_cost"][0]


def test_list_names_the_case_studies(capsys):
    assert cli.main(["list"]) == 0
    assert "two_link" in capsys.readouterr().out


def test_unknown_case_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["run", "no_such_case", "--out", tmp_path])
    assert "unknown case 'no_such_case'" in str(e.value)
    assert "two_link" in str(e.value)  # it says what is available
