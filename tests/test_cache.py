"""The program store: a later process loads a stored solve instead of tracing it, gets the same
result bit for bit, and never loads a program traced for anything else."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import lie_opt
from tolerances import TOL

PI = np.pi

# A child process: solve the two-link lift (steepest descent, few iterations: a small program)
# with the store in the folder given, and report how often the solve was traced and its result.
CHILD = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import lie_opt
    traces = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, secs, **kw: traces.append(kw.get("fun_name"))
        if event.endswith("jaxpr_trace_duration") else None)
    lie_opt.enable_compilation_cache(sys.argv[1])
    model = lie_opt.load_mjcf(sys.argv[2])
    p = lie_opt.MinEffortProblem(model, [-3.14159, 0.0], [3.14159 / 2, 0.0], 1.0, 7)
    r = lie_opt.solve(p, "steepest_descent", max_iter=int(sys.argv[3]), throw=False)
    print(json.dumps(dict(traces=traces.count("_solve_arrays"), params=r.params.tolist(),
                          cost=float(r.cost), iterations=int(r.iterations))))
    """
)


def _child(folder, xml, max_iter=4) -> dict:
    env = dict(os.environ)
    env.pop("LIE_OPT_NO_CACHE", None)
    p = subprocess.run([sys.executable, "-c", CHILD, str(folder), xml, str(max_iter)], env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _stored(folder) -> list[str]:
    return sorted(f for f in os.listdir(folder / "programs") if f.endswith(".jaxexport"))


def test_a_second_process_loads_the_stored_solve(tmp_path, two_link_xml):
    first = _child(tmp_path, two_link_xml)
    assert first["traces"] == 1 and len(_stored(tmp_path)) >= 1
    again = _child(tmp_path, two_link_xml)
    assert again["traces"] == 0  # loaded, not traced
    assert again["params"] == first["params"] and again["cost"] == first["cost"]
    # Another static argument is another program: traced and stored beside the first.
    other = _child(tmp_path, two_link_xml, max_iter=2)
    assert other["traces"] == 1 and other["iterations"] == 2
    # A damaged file is exported anew, not trusted.
    for name in _stored(tmp_path):
        (tmp_path / "programs" / name).write_bytes(b"not a program")
    repaired = _child(tmp_path, two_link_xml)
    assert repaired["traces"] == 1 and repaired["params"] == first["params"]


@pytest.fixture
def store(tmp_path):
    """The store in a fresh folder for one test, the suite's own folder afterwards."""
    folder = lie_opt.enable_compilation_cache(tmp_path)
    yield folder
    lie_opt.enable_compilation_cache()


def test_the_stored_solve_equals_the_traced_one(store, lift):
    """Against the same solve under a user's jit with lie_opt's compiler options."""
    import jax

    stored = lie_opt.solve(lift, "newton", max_iter=3, throw=False)
    assert _stored(store)
    traced = jax.jit(lambda p: lie_opt.solve(p, "newton", max_iter=3, throw=False),
                     compiler_options=lie_opt.compiler_options())(lift)
    assert int(stored.status) == int(traced.status)
    assert int(stored.iterations) == int(traced.iterations)
    for a, b in [(stored.params, traced.params), (stored.cost, traced.cost),
                 (stored.history.cost[:4], traced.history.cost[:4])]:
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=TOL["stored_vs_traced"], atol=0)


def test_a_stored_batch_equals_the_traced_one(store, lift):
    import jax

    starts = np.array([[-PI / 2, 0.0], [-1.0, 0.5], [np.nan, 0.0]])  # one NaN member
    goals = np.array([[PI / 2, 0.0], [1.0, -0.5], [1.0, 0.0]])
    solve = lambda p, s, g: lie_opt.solve_batch(p, s, g, max_iter=5)
    stored = solve(lift, starts, goals)
    assert len(_stored(store)) == 1
    traced = jax.jit(solve, compiler_options=lie_opt.compiler_options())(lift, starts, goals)
    np.testing.assert_array_equal(np.asarray(stored.status), np.asarray(traced.status))
    np.testing.assert_allclose(np.asarray(stored.params), np.asarray(traced.params),
                               rtol=TOL["stored_vs_traced"], atol=0)
    # Each member's problem carries its own boundary values, as the traced batch's does.
    np.testing.assert_array_equal(np.asarray(stored.problem.start), np.asarray(traced.problem.start))
    assert stored.member(1).problem.start.shape == lift.start.shape


def test_problems_of_another_structure_are_other_programs(store, two_link):
    import jax

    lie_opt.solve(lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 7), "steepest_descent",
                  max_iter=2, throw=False)
    n = len(_stored(store))
    lie_opt.solve(lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 8), "steepest_descent",
                  max_iter=2, throw=False)
    assert len(_stored(store)) == n + 1
    # Static data alone (a prismatic elbow: the same shapes) makes another program too, and its
    # result is that model's, not the stored revolute one's.
    slide = two_link.replace(joint_kinds=("revolute", "prismatic"))
    p = lie_opt.MinEffortProblem(slide, [0.0, 0.0], [1.0, 0.0], 1.0, 8)
    r = lie_opt.solve(p, "steepest_descent", max_iter=2, throw=False)
    assert len(_stored(store)) == n + 2
    traced = jax.jit(lambda p: lie_opt.solve(p, "steepest_descent", max_iter=2, throw=False),
                     compiler_options=lie_opt.compiler_options())(p)
    np.testing.assert_allclose(np.asarray(r.params), np.asarray(traced.params),
                               rtol=TOL["stored_vs_traced"], atol=0)
    # The same structure with other numbers (boundary values, duration) is the same program.
    lie_opt.solve(lie_opt.MinEffortProblem(two_link, [0.5, 0.1], [-1.0, 0.0], 2.0, 8), "steepest_descent",
                  max_iter=2, throw=False)
    assert len(_stored(store)) == n + 2


def test_problems_with_callables_are_traced_not_stored(store, two_link):
    jerk = lambda t, q, qd, qdd, tau: 1e-3 * (qdd @ qdd)
    p = lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 7, terms=(jerk,))
    r = lie_opt.solve(p, "steepest_descent", max_iter=2, throw=False)
    assert np.isfinite(float(r.cost))
    assert _stored(store) == []


def test_no_cache_turns_the_store_off(store, monkeypatch, two_link):
    monkeypatch.setenv("LIE_OPT_NO_CACHE", "1")
    assert lie_opt.enable_compilation_cache(store) is None
    p = lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 7)
    lie_opt.solve(p, "steepest_descent", max_iter=2, throw=False)
    assert _stored(store) == []


def test_the_caches_go_where_enabled_and_off_when_disabled(store, tmp_path, two_link):
    """Each enable_compilation_cache call sends later executables and stored solves to its own
    folder (not to one an earlier call opened); disable_compilation_cache writes nothing more
    and gives JAX back the settings it had before the first enable; enabling works again."""
    import jax
    import jax.numpy as jnp

    def entries(folder):
        return sorted(p.name for p in folder.iterdir() if p.name != "programs")

    def compile_new(offset):  # a program never compiled before
        jax.jit(lambda x: jnp.cos(x) + offset)(np.arange(5.0))

    lie_opt.disable_compilation_cache()  # the suite's own cache off: JAX's settings as at start
    jax_settings = lambda: [jax.config.jax_compilation_cache_dir,
                            jax.config.jax_persistent_cache_min_compile_time_secs]
    settings = jax_settings()
    p = lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 7)
    first, second, third = tmp_path / "first", tmp_path / "second", tmp_path / "third"
    for folder, offset in ((first, 17.0), (second, 19.0)):
        lie_opt.enable_compilation_cache(folder)
        compile_new(offset)
        assert entries(folder), folder.name
    lie_opt.solve(p, "steepest_descent", max_iter=3, throw=False)
    assert not _stored(first) and len(_stored(second)) == 1
    before = (entries(first), entries(second))

    lie_opt.disable_compilation_cache()
    assert jax_settings() == settings
    compile_new(23.0)
    lie_opt.solve(p, "steepest_descent", max_iter=4, throw=False)
    assert (entries(first), entries(second)) == before and len(_stored(second)) == 1

    lie_opt.enable_compilation_cache(third)
    compile_new(29.0)
    assert entries(third)


def test_compiler_options_are_lie_opts_own_and_can_be_turned_off(monkeypatch):
    import jax

    options = lie_opt.compiler_options()
    if jax.default_backend() == "cpu":
        assert options == {"xla_cpu_use_fusion_emitters": False}
    monkeypatch.setenv("LIE_OPT_FAST_COMPILE", "1")
    if jax.default_backend() == "cpu":
        assert lie_opt.compiler_options() == {
            "xla_cpu_use_fusion_emitters": False, "xla_backend_optimization_level": 0,
            "xla_disable_hlo_passes": "while-loop-invariant-code-motion,simplify-while-loops"}
    monkeypatch.setenv("LIE_OPT_XLA_DEFAULTS", "1")
    assert lie_opt.compiler_options() is None


def test_compiler_options_follow_the_default_device(monkeypatch):
    """A CPU chosen with jax.default_device on a GPU host compiles with lie_opt's CPU options;
    the GPU itself with XLA's defaults."""
    import jax

    for name in ("LIE_OPT_FAST_COMPILE", "LIE_OPT_XLA_DEFAULTS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert lie_opt.compiler_options() is None
    with jax.default_device(jax.devices("cpu")[0]):
        assert lie_opt.compiler_options() == {"xla_cpu_use_fusion_emitters": False}


LOOP_PASSES_SCRIPT = textwrap.dedent(
    """
    import json
    import os
    import re

    import jax
    import jax.numpy as jnp

    import lie_opt

    def sine_in_loop(text):  # a sine in a computation reachable from a while loop's body
        comps, cur = {}, None
        for line in text.splitlines():
            m = re.match(r"^(?:ENTRY )?%?([\\w.\\-]+) [^=]*\\{$", line)
            if m:
                cur = m.group(1)
                comps[cur] = ""
            elif cur:
                comps[cur] += line + "\\n"
        inside, todo = set(), re.findall(r"body=%?([\\w.\\-]+)", text)
        while todo:
            c = todo.pop()
            if c in comps and c not in inside:
                inside.add(c)
                todo += re.findall(r"(?:calls|body|condition|to_apply)=%?([\\w.\\-]+)", comps[c])
        return any(" sine(" in comps[c] for c in inside)

    os.environ["LIE_OPT_FAST_COMPILE"] = "1"
    fast = lie_opt.compiler_options()
    plain = {k: v for k, v in fast.items() if k != "xla_disable_hlo_passes"}
    f = lambda c, x: jax.lax.fori_loop(0, 10, lambda i, x: x * jnp.sin(c) + 1.0, x)
    lowered = jax.jit(f).lower(1.0, jnp.ones(3))
    print(json.dumps([sine_in_loop(lowered.compile(o).as_text()) for o in (fast, plain)]))
    """
)


def test_the_fast_compile_options_turn_the_loop_passes_off():
    """XLA ignores pass names it does not know, so the fast-compile options are checked by
    their effect, in a process without the suite's XLA_FLAGS: a loop-invariant sine stays in
    the loop's body with them, and loop-invariant code motion hoists it without them."""
    import jax

    if jax.default_backend() != "cpu":
        pytest.skip("the fast-compile options are the CPU's")
    env = dict(os.environ, XLA_FLAGS="")
    p = subprocess.run([sys.executable, "-c", LOOP_PASSES_SCRIPT], env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads(p.stdout.strip().splitlines()[-1]) == [True, False]


def test_fast_compilation_compiles_a_loaded_program_anew(store, monkeypatch, two_link):
    """A stored solve already loaded in this process compiles again once LIE_OPT_FAST_COMPILE=1
    changes lie_opt's options (and not again after), with the same result to rounding (the
    suite compiles at level 0 by XLA_FLAGS, so the two levels differ here only with
    LIE_OPT_TEST_XLA_OPT=1)."""
    import jax

    if jax.default_backend() != "cpu":
        pytest.skip("the fast-compile options are the CPU's")
    compiles = []
    listener = lambda event, secs, **kw: compiles.append(event) if event.endswith("backend_compile_duration") else None
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        p = lie_opt.MinEffortProblem(two_link, [0.0, 0.3], [1.0, -0.2], 1.0, 7)
        solve = lambda: lie_opt.solve(p, "steepest_descent", max_iter=3, throw=False)
        optimized = solve()
        monkeypatch.setenv("LIE_OPT_FAST_COMPILE", "1")
        before = len(compiles)
        fast = solve()
        assert len(compiles) > before  # compiled with the new options, not the loaded executable
        before = len(compiles)
        solve()
        assert len(compiles) == before
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert len(_stored(store)) >= 1
    np.testing.assert_allclose(fast.params, optimized.params, rtol=TOL["fast_vs_optimized_compile"], atol=0)


def test_a_problem_closed_over_inside_a_users_jit_is_traced_there(store, two_link):
    import jax

    p = lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 7)
    solve = lambda: lie_opt.solve(p, "steepest_descent", max_iter=2, throw=False)
    inside = jax.jit(lambda: solve().cost)()  # concrete arguments, inside a trace
    assert _stored(store) == []
    eager = solve()  # the eager call still stores, and agrees
    assert len(_stored(store)) == 1
    np.testing.assert_allclose(float(inside), float(eager.cost), rtol=TOL["stored_vs_traced"])


def test_a_compiled_solve_is_the_solve_and_later_solves_reuse_it(store, two_link):
    """The command line's compile-then-run path builds ``solve``'s own program: the same result
    bit for bit, and a later ``solve`` of a problem of the same structure (other numbers) runs
    it with no trace, compilation or cache read, giving that problem's own optimum."""
    import jax

    from lie_opt._src.solvers import compiled_solve

    events = []
    listener = lambda event, secs, **kw: events.append((event, kw.get("fun_name")))
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        p = lie_opt.MinEffortProblem(two_link, [0.0, 0.0], [1.0, 0.0], 1.0, 7)
        run = compiled_solve(p, "steepest_descent", max_iter=3)
        traced = [e for e in events if e[1] == "_solve_arrays"]
        assert len(traced) >= 1 and _stored(store)
        n = len(events)
        r = run()
        q = lie_opt.MinEffortProblem(two_link, [0.3, 0.0], [1.0, 0.2], 1.5, 7)
        again = lie_opt.solve(q, "steepest_descent", max_iter=3, throw=False)
        later = [e[0] for e in events[n:]]
        assert not [e for e in later if "trace" in e or "compil" in e or "cache" in e], later
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    same = lie_opt.solve(p, "steepest_descent", max_iter=3, throw=False)
    for a, b in [(r.params, same.params), (r.cost, same.cost), (r.iterations, same.iterations)]:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # and ``again`` is q's own solve, not p's result
    fresh = jax.jit(lambda q: lie_opt.solve(q, "steepest_descent", max_iter=3, throw=False),
                    compiler_options=lie_opt.compiler_options())(q)
    np.testing.assert_allclose(np.asarray(again.params), np.asarray(fresh.params),
                               rtol=TOL["stored_vs_traced"], atol=0)


def test_a_compiled_program_refuses_arguments_of_another_structure(store):
    """``StoredJit.compile``'s function runs its own program only: arguments of another pytree
    structure (same leaf shapes) raise instead of silently running it."""
    import jax.numpy as jnp

    from lie_opt._src.cache import stored_jit

    @stored_jit()
    def offset(d):
        return d["a"] - d.get("b", 100.0)

    x, y = jnp.ones(3), jnp.full(3, 2.0)
    run = offset.compile({"a": x, "b": y})
    np.testing.assert_array_equal(np.asarray(run({"a": x, "b": y})), -np.ones(3))
    with pytest.raises(TypeError, match="structure"):
        run({"a": x, "c": y})
    np.testing.assert_array_equal(np.asarray(offset({"a": x, "c": y})), -99 * np.ones(3))
