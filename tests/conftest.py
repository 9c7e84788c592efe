"""Shared test set-up: float64 everywhere, deterministic random states, the two-link lift.

The suite is dominated by XLA compile time, not run time, on the 2-core CI machine, so the
tests compile with XLA's backend optimisation level 0 (about a third less CPU time), with the
classic CPU fusion emitters that lie_opt's own programs use (``lie_opt.compiler_options()``:
about half the compile time) and without XLA's while-loop simplifier and loop-invariant code
motion (a third less again for the solve programs, whose loop bodies are large). All three
change results by rounding only (~1e-14, well inside tests/tolerances.py); benchmarks and users
keep XLA's optimisation level, and test_solvers.py::test_solve_with_default_xla_optimization
runs a solve with it. Set LIE_OPT_TEST_XLA_OPT=1 to run the whole suite with XLA's defaults.
"""

import os
import shutil
import tempfile

# One persistent compilation cache per test run, shared by the xdist workers (they inherit the
# variable from the controller, which loads this file first) and removed at the end: a program
# that two workers (or two tests, e.g. an eager and a jitted solve) need compiles once, and the
# user's own cache is never touched. LIE_OPT_NO_CACHE=1 turns it off.
if "LIE_OPT_CACHE_DIR" not in os.environ:
    os.environ["LIE_OPT_CACHE_DIR"] = tempfile.mkdtemp(prefix="lie_opt_test_cache_")
# Rendering tests run headless: MuJoCo's EGL backend (GPU or Mesa), chosen before mujoco loads.
os.environ.setdefault("MUJOCO_GL", "egl")

# At optimisation level 0 these two passes take a third to a half of a solve program's compile
# time and leave its run time within 15 % (benchmarks/results/cold_start_cpu/, "While-loop
# passes at level 0").
TEST_SKIPPED_HLO_PASSES = ("while-loop-invariant-code-motion", "simplify-while-loops")

if os.environ.get("LIE_OPT_TEST_XLA_OPT") != "1":
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" not in flags:
        flags += " --xla_backend_optimization_level=0"
    if "xla_cpu_use_fusion_emitters" not in flags:
        flags += " --xla_cpu_use_fusion_emitters=false"
    if "xla_disable_hlo_passes" not in flags:
        flags += " --xla_disable_hlo_passes=" + ",".join(TEST_SKIPPED_HLO_PASSES)
    os.environ["XLA_FLAGS"] = flags.strip()

import jax  # noqa: E402  (after XLA_FLAGS)

jax.config.update("jax_enable_x64", True)

import lie_opt  # noqa: E402

lie_opt.enable_compilation_cache()

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property tests draw the same examples on every run (derandomized: a fixed seed per test), so a
# failure is reproducible and a pass means the same thing each time.
settings.register_profile("lie_opt", derandomize=True, deadline=None)
settings.load_profile("lie_opt")

PI = np.pi


# The paper's case study 1 (two-link lift), shared by test_problem.py and test_solvers.py; its
# Newton solve compiles once per session.
@pytest.fixture(scope="session")
def two_link_xml():
    from importlib import resources

    return str(resources.files("lie_opt.models") / "two_link.xml")


@pytest.fixture(scope="session")
def two_link(two_link_xml):
    import lie_opt

    return lie_opt.load_mjcf(two_link_xml)


@pytest.fixture(scope="session")
def lift(two_link):
    import lie_opt

    return lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0)


@pytest.fixture(scope="session")
def newton_solution(lift):
    import lie_opt

    return lie_opt.solve(lift, "newton")


# Closed chains shared by test_closure.py and test_closed_dynamics.py.
@pytest.fixture(scope="session")
def four_bar():
    import lie_opt
    from lie_opt.models.generators import four_bar_xml

    return lie_opt.load_mjcf(four_bar_xml())


@pytest.fixture(scope="session")
def arm():
    from lie_opt import models

    return models.closed_chain()


def pytest_sessionfinish(session):
    if not hasattr(session.config, "workerinput"):  # the controller (or a run without xdist)
        folder = os.environ.get("LIE_OPT_CACHE_DIR", "")
        if os.path.basename(folder).startswith("lie_opt_test_cache_"):
            shutil.rmtree(folder, ignore_errors=True)
