"""Plant known bugs in a copy of the repository and check that the tests catch them.

For each mutation (file, old text, new text, tests) below: copy the repository (without .venv,
.git and caches) to a temporary directory, replace ``old`` by ``new`` in ``file`` (the text must
occur exactly once), check that ``import lie_opt`` in that copy resolves to the copy's mutated
module, and run ``python -m pytest -x -q`` on the listed test files (or node ids) there, with
PYTHONPATH pointing at the copy. pytest failing is "caught" (with the first failing test, which
is then re-run on an unmutated copy to confirm that it passes there); pytest passing is
"survived". Mutations run one after the other.

    python tools/mutation_check.py               # every mutation
    python tools/mutation_check.py --list        # names only
    python tools/mutation_check.py --only newton_floor bfgs_secant

Exit status 0 when every mutation was caught, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

REPO = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(".venv", ".git", "__pycache__", ".pytest_cache", ".hypothesis",
                                "*.egg-info", "results", ".snap", "*.pyc")


class Mutation(NamedTuple):
    file: str  # relative to the repository root
    old: str  # text to replace; must occur exactly once
    new: str
    tests: tuple[str, ...]  # test files or node ids, relative to the repository root


S = "lie_opt/_src/"
T = "tests/"

MUTATIONS: dict[str, Mutation] = {
    # --- solvers
    "newton_floor": Mutation(  # |lambda| + 1 instead of max(|lambda|, eps max|lambda|)
        S + "solvers.py",
        "lam_mod = jnp.maximum(jnp.abs(lam), floor)",
        "lam_mod = jnp.abs(lam) + 1.0",
        (T + "test_solvers.py",)),
    "multiplier_twist_without_ancestors": Mutation(  # Lam_i = S_i lam_i, not a sum up the tree
        S + "derivatives.py",
        "Lam = anc @ (S * lam[:, None])",
        "Lam = S * lam[:, None]",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "contracted_sweep_loses_coriolis_weight": Mutation(  # -qd ad*_S alphabar not moved onto V^ab
        S + "derivatives.py",
        "_subtree_sums(model, beta - qd[:, None] * ua)",
        "_subtree_sums(model, beta)",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "shared_weights_see_no_torques": Mutation(  # the multipliers formed from zero torques
        S + "derivatives.py",
        "lam = weights(tau, D)",
        "lam = weights(jnp.zeros_like(tau), D)",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "unconverged_derivative_by_select": Mutation(  # reverse mode: a silent 0, not NaN
        S + "solvers.py",
        "    return dtheta * scale, dcost * scale",
        "    ok = status == Status.CONVERGED\n    return jnp.where(ok, dtheta, jnp.nan), jnp.where(ok, dcost, jnp.nan)",
        (T + "test_solvers.py::test_grad_through_solve_batch_is_per_member_and_nan_where_not_converged",)),
    "pool_skips_a_member": Mutation(  # a refilled slot takes the member after the next one
        S + "solvers.py",
        "idx = jnp.where(done, queued + jnp.cumsum(done) - 1, idx)",
        "idx = jnp.where(done, queued + jnp.cumsum(done), idx)",
        (T + "test_solvers.py::test_bad_members_do_not_spoil_a_batch",)),
    "pool_keeps_the_old_state": Mutation(  # a refilled slot continues from its last member's state
        S + "solvers.py",
        "slot = _select(done, jax.vmap(fresh)(idx), slot)",
        "slot = _select(done, jax.vmap(fresh)(idx)._replace(theta=slot.theta), slot)",
        (T + "test_solvers.py::test_bad_members_do_not_spoil_a_batch",)),
    "pool_inherits_the_inverse_hessian": Mutation(  # a new member starts from the old BFGS matrix
        S + "solvers.py",
        "slot = _select(done, jax.vmap(fresh)(idx), slot)",
        "slot = _select(done, jax.vmap(fresh)(idx)._replace(inv_hessian=slot.inv_hessian), slot)",
        (T + "test_solvers.py::test_a_bfgs_pool_gives_every_member_its_own_solve",)),
    "pool_advances_stopped_slots": Mutation(  # a stopped slot is evaluated and stepped again
        S + "solvers.py",
        "return _select(s.status == Status.RUNNING, m.advance(member(jnp.minimum(i, B - 1)), s), s)",
        "return m.advance(member(jnp.minimum(i, B - 1)), s)",
        (T + "test_solvers.py::test_bad_members_do_not_spoil_a_batch",)),
    "default_slots_vmapped": Mutation(  # slots="auto" never pools on a CPU
        S + "solvers.py",
        'return CPU_SLOTS if platform == "cpu" and per_device >= CPU_POOL_FROM else None',
        "return None",
        (T + "test_solvers.py::test_the_default_on_a_cpu_is_a_pool_of_16_slots",)),
    "default_slots_whole_batch": Mutation(  # slots="auto" counts the whole batch on a mesh
        S + "solvers.py",
        "slots = _resolved_slots(slots, mesh.devices.flat[0].platform, (B + pad) // k)",
        "slots = _resolved_slots(slots, mesh.devices.flat[0].platform, B)",
        (T + "test_solvers.py::test_sharded_batch_equals_unsharded_on_four_cpu_devices",)),
    "pool_tangent_of_another_member": Mutation(  # the pool's derivative uses the wrong start
        S + "solvers.py",
        "dtheta, dcost = jax.vmap(one)(out[0], out[3], starts, goals, durations, *tangents[1:4])",
        "dtheta, dcost = jax.vmap(one)(out[0], out[3], starts[::-1], goals, durations, *tangents[1:4])",
        (T + "test_solvers.py::test_grad_through_solve_batch_is_per_member_and_nan_where_not_converged",)),
    "backtrack_ignores_active": Mutation(  # a stopped batch member keeps the line search going
        S + "solvers.py",
        "(0, alpha0, J, ~jnp.asarray(active))",
        "(0, alpha0, J, jnp.zeros((), bool))",
        (T + "test_solvers.py",)),
    "bfgs_zoom_ignores_stopped": Mutation(  # a stopped member's zoom search runs on NaN
        S + "solvers.py",
        "pick = lambda real, stand_in: jnp.where(running, real, stand_in)",
        "pick = lambda real, stand_in: real",
        (T + "test_solvers.py",)),
    "newton_floor/quadratic_convergence": Mutation(
        S + "solvers.py",
        "lam_mod = jnp.maximum(jnp.abs(lam), floor)",
        "lam_mod = jnp.abs(lam) + 1.0",
        (T + "test_solvers.py::test_newton_converges_quadratically_near_the_optimum",)),
    "bfgs_secant": Mutation(  # V = I - rho y s^T: H_new y != s
        S + "solvers.py",
        "V = eye - rho * jnp.outer(s, y)",
        "V = eye - rho * jnp.outer(y, s)",
        (T + "test_solvers.py",)),
    "bfgs_first_step_scaling": Mutation(  # the first update starts from I, not (s.y / y.y) I
        S + "solvers.py",
        "H0 = jnp.where(first & (sy > 0), (sy / jnp.maximum(y @ y, 1e-300)) * eye, Hinv)",
        "H0 = jnp.where(first & (sy > 0), eye, Hinv)",
        (T + "test_solvers.py",)),
    "steepest_descent_does_nothing": Mutation(
        S + "solvers.py",
        "d = -x.grad",
        "d = 0.0 * x.grad",
        (T + "test_solvers.py",)),
    "no_convergence_test_at_iteration_zero": Mutation(
        S + "solvers.py",
        "status = jnp.where(_converged(x.cost, gnorm, gtol, atol), Status.CONVERGED, Status.RUNNING)",
        "status = jnp.where(_converged(x.cost, gnorm, gtol, atol) & (k > 0), Status.CONVERGED, "
        "Status.RUNNING)",
        (T + "test_solvers.py",)),
    # --- problem
    "gauss_newton_halved": Mutation(  # Gauss-Newton PSD and different from exact, but wrong
        S + "problem.py",
        "H_u = E.T @ Hz @ E",
        'H_u = E.T @ Hz @ E * (1.0 if hessian == "exact" else 0.5)',
        (T + "test_problem.py",)),
    "sample_ignores_free_time": Mutation(
        S + "problem.py",
        "T = float(self.unpack(theta)[1])",
        "T = float(self.duration)",
        (T + "test_problem.py",)),
    # --- closed chains
    "redundant_weight_not_inverted": Mutation(  # W stored where W^-1 belongs
        S + "closed_dynamics.py",
        'weight_inv=jnp.asarray(np.linalg.inv(check_weight("weight", weight, len(act))))',
        'weight_inv=jnp.asarray(check_weight("weight", weight, len(act)))',
        (T + "test_closed_dynamics.py",)),
    "redundant_weight_not_inverted/rower": Mutation(
        S + "closed_dynamics.py",
        'weight_inv=jnp.asarray(np.linalg.inv(check_weight("weight", weight, len(act))))',
        'weight_inv=jnp.asarray(check_weight("weight", weight, len(act)))',
        (T + "test_closed_dynamics.py::test_rower_torques_balance_virtual_work_with_minimum_weighted_norm",)),
    "redundant_weight_not_inverted/derivatives_effort": Mutation(
        S + "closed_dynamics.py",
        'weight_inv=jnp.asarray(np.linalg.inv(check_weight("weight", weight, len(act))))',
        'weight_inv=jnp.asarray(check_weight("weight", weight, len(act)))',
        (T + "test_closed_dynamics.py::test_torque_derivatives_analytic_autodiff_fd",)),
    "continuation_skipped": Mutation(  # every closure step at q_a: no path from the reference
        S + "closed_dynamics.py",
        "frac = jnp.minimum((k + 1) / K, 1.0) if K > 0 else 1.0",
        "frac = 1.0",
        (T + "test_closed_dynamics.py::test_continuation_keeps_the_assembly_branch_of_the_reference",)),
    "closed_dqd_direction_sign": Mutation(  # dJ[d qd / d q_a] with the wrong sign
        S + "closed_derivatives.py",
        'dJ_dqd = jnp.einsum("li,lrn->irn", dqd_dqa, dJ)',
        'dJ_dqd = -jnp.einsum("li,lrn->irn", dqd_dqa, dJ)',
        (T + "test_closed_dynamics.py::test_torque_derivatives_analytic_autodiff_fd",)),
    "replay_ignores_wrenches": Mutation(  # the simulation leaves out the link wrenches
        S + "replay.py",
        "    if f_ext is None:  # nothing to add",
        "    if True:  # nothing to add",
        (T + "test_replay.py::test_link_wrenches_are_replayed",)),
    "compiled_solve_other_program": Mutation(  # the command line's program is not solve's
        S + "solvers.py",
        'a["max_iter"], a["gtol"], a["atol"], a["max_linesearch_steps"])',
        'a["max_iter"], a["gtol"], a["atol"], a["max_linesearch_steps"] - 1)',
        (T + "test_cache.py::test_a_compiled_solve_is_the_solve_and_later_solves_reuse_it",)),
    "executable_loses_output": Mutation(  # os._exit without flushing stdout
        S + "cli.py",
        "    sys.stdout.flush()\n    sys.stderr.flush()\n    os._exit(code)",
        "    sys.stderr.flush()\n    os._exit(code)",
        (T + "test_cli.py::test_the_executable_flushes_its_output_and_keeps_exit_codes",)),
    "device_array_aliases": Mutation(  # a built model shares the caller's numpy buffer
        S + "pytree.py",
        "    return jax.device_put(np.array(value, copy=True))",
        "    return jax.device_put(np.asarray(value))",
        (T + "test_model.py::test_built_models_and_problems_own_their_numbers",)),
    "compiled_structure_unchecked": Mutation(  # a compiled program runs on any argument tree
        S + "cache.py",
        "            if tree != treedef:",
        "            if False:",
        (T + "test_cache.py::test_a_compiled_program_refuses_arguments_of_another_structure",)),
    "stored_call_ignores_options": Mutation(  # a loaded program keeps the options it had
        S + "cache.py",
        "        key = (path, repr(compiler_options()))",
        "        key = (path, '')",
        (T + "test_cache.py::test_fast_compilation_compiles_a_loaded_program_anew",)),
    "cache_keeps_the_first_folder": Mutation(  # JAX's cache stays where it was first opened
        S + "cache.py",
        "        jax.config.update(k, v)\n    _jax_cache.reset_cache()\n",
        "        jax.config.update(k, v)\n",
        (T + "test_cache.py::test_the_caches_go_where_enabled_and_off_when_disabled",)),
    "disable_keeps_jax_cache": Mutation(  # disable_compilation_cache leaves JAX's cache writing
        S + "cache.py",
        "        _set_jax_cache(**_state[\"jax_settings\"])\n",
        "        pass\n",
        (T + "test_cache.py::test_the_caches_go_where_enabled_and_off_when_disabled",)),
    "no_parameters_eigen_floor": Mutation(  # the eigenvalue floor of an empty Hessian fails
        S + "solvers.py",
        "jnp.max(jnp.abs(lam), initial=0.0)",
        "jnp.max(jnp.abs(lam))",
        (T + "test_solvers.py::test_a_problem_without_free_parameters_is_its_trajectorys_cost",)),
    "no_parameters_bfgs_stand_in": Mutation(  # BFGS's stand-in direction indexes an empty vector
        S + "solvers.py",
        "    e = (jnp.arange(theta.shape[0]) == 0).astype(theta.dtype)",
        "    e = jnp.zeros_like(theta).at[0].set(1.0)",
        (T + "test_solvers.py::test_a_problem_without_free_parameters_is_its_trajectorys_cost",)),
    "no_parameters_multistart": Mutation(  # np.tile of an empty guess is a read-only view
        S + "solvers.py",
        "np.repeat(line[None], int(num_starts), axis=0)",
        "np.tile(line, (int(num_starts), 1))",
        (T + "test_solvers.py::test_a_problem_without_free_parameters_is_its_trajectorys_cost",)),
    "negative_tolerance_accepted": Mutation(  # a negative gtol or penalty weight passes
        S + "checks.py",
        "v < 0 or (positive and v == 0)",
        "(positive and v == 0)",
        (T + "test_solvers.py::test_solver_options_are_checked_naming_the_argument",
         T + "test_problem.py::test_bad_problem_arguments_name_the_argument")),
    "sample_times_clamped": Mutation(  # times outside [0, T] silently clamped again
        S + "problem.py",
        "        if bad.size:\n",
        "        if False:\n",
        (T + "test_solvers.py::test_members_and_sample_times_out_of_range_are_refused",)),
    "member_index_clamped": Mutation(  # a member index past the batch clamps to the last
        S + "solvers.py",
        "        if k is None or not -B <= k < B:",
        "        if k is None or not -B <= k:",
        (T + "test_solvers.py::test_members_and_sample_times_out_of_range_are_refused",)),
    "init_dtype_kept": Mutation(  # a float32 guess reaches the float64 program
        S + "solvers.py",
        "theta0 = jnp.asarray(a, theta0.dtype)",
        "theta0 = jnp.asarray(a)",
        (T + "test_solvers.py::test_a_guess_of_another_dtype_is_taken_in_the_problems",)),
    "summary_nan_kept": Mutation(  # NaN written into summary.json
        S + "cli.py",
        "    if isinstance(obj, float) and not math.isfinite(obj):\n        return None",
        "    if isinstance(obj, float) and not math.isfinite(obj):\n        return obj",
        (T + "test_cli.py::test_summary_is_strict_json_with_nan_as_null",)),
    "join_order_not_inverted": Mutation(  # the permutation itself, not its inverse
        S + "closed_dynamics.py",
        "order = np.argsort(np.asarray(self.independent + self.dependent, dtype=int))",
        "order = np.asarray(self.independent + self.dependent, dtype=int)",
        (T + "test_closed_dynamics.py",)),
    "fast_compile_leaks": Mutation(  # the command's fast-compile setting stays on after it
        S + "cli.py",
        '            os.environ.pop("LIE_OPT_FAST_COMPILE", None)',
        "            pass",
        (T + "test_cli.py::test_a_command_compiles_fast_unless_told_to_optimize",)),
    "command_compiles_optimized": Mutation(  # a command without --optimize compiles fully
        S + "cli.py",
        'os.environ["LIE_OPT_FAST_COMPILE"] = "0" if args.optimize else "1"',
        'os.environ["LIE_OPT_FAST_COMPILE"] = "0"',
        (T + "test_cli.py::test_a_command_compiles_fast_unless_told_to_optimize",
         T + "test_cli.py::test_run_two_link_newton_writes_results")),
    "optimize_ignored": Mutation(  # --optimize compiles with the fast options all the same
        S + "cli.py",
        'os.environ["LIE_OPT_FAST_COMPILE"] = "0" if args.optimize else "1"',
        'os.environ["LIE_OPT_FAST_COMPILE"] = "1"',
        (T + "test_cli.py::test_a_command_compiles_fast_unless_told_to_optimize",)),
    "fast_compile_keeps_loop_passes": Mutation(  # the fast options keep XLA's while-loop passes
        S + "cache.py",
        '    "xla_disable_hlo_passes": "while-loop-invariant-code-motion,simplify-while-loops",\n}',
        "}",
        (T + "test_cache.py::test_compiler_options_are_lie_opts_own_and_can_be_turned_off",
         T + "test_cache.py::test_the_fast_compile_options_turn_the_loop_passes_off",
         T + "test_cli.py::test_a_command_compiles_fast_unless_told_to_optimize")),
    "fast_compile_ignored": Mutation(  # LIE_OPT_FAST_COMPILE=1 changes nothing
        S + "cache.py",
        "        options.update(FAST_COMPILE_OPTIONS)",
        "        pass",
        (T + "test_cache.py::test_compiler_options_are_lie_opts_own_and_can_be_turned_off",
         T + "test_cache.py::test_fast_compilation_compiles_a_loaded_program_anew")),
    # --- tree dynamics and derivatives
    "exp_half_angle_lost": Mutation(  # sin^2(q/2) for 1 - cos q in the closed-form exponential
        S + "dynamics.py",
        "c = jnp.where(revolute, 2.0 * jnp.sin(0.5 * q) ** 2, jnp.zeros_like(q))",
        "c = jnp.where(revolute, jnp.sin(0.5 * q) ** 2, jnp.zeros_like(q))",
        (T + "test_dynamics.py::test_joint_transforms_and_adjoints_are_the_exponentials",)),
    "compose_subtracts_the_offset": Mutation(  # p_ac = R_ab p_bc - p_ab
        S + "lie.py",
        "p = small_matmul(R_ab, T_bc[..., :3, 3:]) + T_ab[..., :3, 3:]",
        "p = small_matmul(R_ab, T_bc[..., :3, 3:]) - T_ab[..., :3, 3:]",
        (T + "test_lie.py::test_compose_and_small_matmul_are_the_matrix_products",)),
    "adjoint_turns_forward": Mutation(  # exp(+q ad_S) for exp(-q ad_S) in X_i
        S + "dynamics.py",
        "return X0 - s[:, None, None] * X1 + c[:, None, None] * X2",
        "return X0 + s[:, None, None] * X1 + c[:, None, None] * X2",
        (T + "test_dynamics.py::test_inverse_dynamics_matches_mj_inverse",)),
    "transform_turns_backward": Mutation(  # M exp(-[S] q) for M exp([S] q) in T_i
        S + "dynamics.py",
        "return model.home + s[:, None, None] * MS + c[:, None, None] * (MS @ S)",
        "return model.home - s[:, None, None] * MS + c[:, None, None] * (MS @ S)",
        (T + "test_dynamics.py::test_joint_transforms_and_adjoints_are_the_exponentials",)),
    "tensor_slices_reversed": Mutation(  # the unit weight's twist S_{n-1-i} in place of S_i
        S + "derivatives.py",
        "Si, Sm, Vm = S[:, None], S[None], V[None]",
        "Si, Sm, Vm = S[::-1, None], S[None], V[None]",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "qd_acceleration_column_once": Mutation(  # d Vdot/d qd_k with Sdot_k once, not twice
        S + "derivatives.py",
        "return [(w.a, w.Sdot), (2 * w.Sdot, w.S), (w.S, None)]",
        "return [(w.a, w.Sdot), (w.Sdot, w.S), (w.S, None)]",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "subtree_sums_of_a_chain": Mutation(  # each link adds into the previous one, not its parent
        S + "derivatives.py",
        "            acc[p] = acc[p] + acc[i]",
        "            acc[i - 1] = acc[i - 1] + acc[i]",
        (T + "test_derivatives.py::test_subtree_sums_add_each_links_descendants",
         T + "test_derivatives.py::test_analytic_derivatives")),
    "ad_dual_product_sign": Mutation(  # ad_V^T M loses the v x M_v term's sign
        S + "lie.py",
        "_cross_columns(w, Mw) + _cross_columns(v, Mv)",
        "_cross_columns(w, Mw) - _cross_columns(v, Mv)",
        (T + "test_lie.py::test_duals_are_transposes", T + "test_derivatives.py::test_analytic_derivatives")),
    "gyroscopic_sign": Mutation(  # + ad*_V G V in the link wrenches
        S + "dynamics.py",
        'f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) - lie.ad_dual_apply(',
        'f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) + lie.ad_dual_apply(',
        (T + "test_dynamics.py",)),
    "gyroscopic_sign/forward_dynamics": Mutation(
        S + "dynamics.py",
        'f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) - lie.ad_dual_apply(',
        'f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) + lie.ad_dual_apply(',
        (T + "test_dynamics.py::test_forward_dynamics_matches_mj_forward",)),
    "gyroscopic_sign/energy_balance": Mutation(
        S + "dynamics.py",
        'f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) - lie.ad_dual_apply(',
        'f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) + lie.ad_dual_apply(',
        (T + "test_dynamics.py::test_energy_balance_along_a_spline_motion",)),
    "contracted_hessian_dropped_term": Mutation(  # the V'^T K V' term of lam . d2tau
        S + "derivatives.py",
        "KSd, KS = _mv(Ks, Sdot), _mv(Ks, S)",
        "KSd, KS = 0 * Sdot, 0 * S",
        (T + "test_derivatives.py",)),
    "contracted_diagonal_keeps_vkv_whole": Mutation(  # V'^T K V' not halved on the (q_j, q_j) entries
        S + "derivatives.py",
        "_dots(Rw - 0.5 * KSd, Sdot)",
        "_dots(Rw - KSd, Sdot)",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "unit_jets_path_reversed": Mutation(  # the path from m to i's parent as Vp_m - Vp_i
        S + "derivatives.py",
        "lie.ad_dual_apply(Vp[:, None] - Vp[None], GS[:, None])",
        "lie.ad_dual_apply(Vp[None] - Vp[:, None], GS[:, None])",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "unit_jets_shallower_link": Mutation(  # for m above i, A_m v_m in place of A_i v_i
        S + "derivatives.py",
        "return at_m(A, v) + up * own[:, None]",
        "return at_m(A, v) + up * own[None]",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "unit_jets_bracket_not_negated": Mutation(  # A ad_{S_i} S_m taken as +(A ad_{S_m}) S_i
        S + "derivatives.py",
        "PG = -at_m(GadS, S)",
        "PG = at_m(GadS, S)",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "unit_jets_pairs_transposed": Mutation(  # the pairs' values spread onto (m, i) instead of (i, m)
        S + "derivatives.py",
        "slot[pairs] = np.arange(len(pairs[0]))",
        "slot[pairs[::-1]] = np.arange(len(pairs[0]))",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "unit_jets_masked_pairs_at_m_mask": Mutation(  # all-pairs form: at_m kept above i
        S + "derivatives.py",
        "return sub * lie.small_matmul(A[None], v[:, None, :, None])[..., 0]",
        "return up * lie.small_matmul(A[None], v[:, None, :, None])[..., 0]",
        (T + "test_derivatives.py::test_unit_jets_in_both_pair_forms_equal_autodiff",)),
    "unit_jets_masked_pairs_wrong_mask": Mutation(  # all-pairs form: at_i kept on i's subtree
        S + "derivatives.py",
        "return up * lie.small_matmul(A[:, None], v[None, :, :, None])[..., 0]",
        "return sub * lie.small_matmul(A[:, None], v[None, :, :, None])[..., 0]",
        (T + "test_derivatives.py::test_unit_jets_in_both_pair_forms_equal_autodiff",)),
    "pair_products_dot_columns_reversed": Mutation(  # the dot form pairs row j with column -c
        S + "derivatives.py",
        'return jnp.einsum("...jk,...ck->...jc", X, Y)',
        'return jnp.einsum("...jk,...ck->...jc", X, Y[..., ::-1, :])',
        (T + "test_derivatives.py::test_pair_products_in_both_forms_equal_autodiff",)),
    "hessian_blocks_ug_l_transposed": Mutation(  # -ug_j . L_c taken where c is below j
        S + "derivatives.py",
        "M_q = M_q - jnp.concatenate([anc * ugL, zero, zero], -1)",
        "M_q = M_q - jnp.concatenate([anc.T * ugL, zero, zero], -1)",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    # --- lanes (fused_vmap)
    "lanes_dot_general_reversed_contraction": Mutation(  # pairs entry k with entry K-1-k
        S + "lanes.py",
        "_mul(L[b, m, k], R[b, n, k])",
        "_mul(L[b, m, k], R[b, n, K - 1 - k])",
        (T + "test_lanes.py",)),
    "lanes_sub_reversed": Mutation(  # b - a on lanes
        S + "lanes.py",
        "    return _py(a) - _py(b)",
        "    return _py(b) - _py(a)",
        (T + "test_lanes.py",)),
    "lanes_select_swapped": Mutation(  # a true predicate picks case 0
        S + "lanes.py",
        "jnp.where(which, full[1], full[0])",
        "jnp.where(which, full[0], full[1])",
        (T + "test_lanes.py",)),
    "lanes_pad_interior_dropped": Mutation(  # lax.pad's interior padding ignored
        S + "lanes.py",
        "if interior and i + 1 < x.shape[axis]:",
        "if False:",
        (T + "test_lanes.py",)),
    "lanes_pallas_every_program_one_block": Mutation(  # each grid program reads block 0
        S + "lanes.py",
        "pl.BlockSpec((rows, block), lambda b: (0, b))",
        "pl.BlockSpec((rows, block), lambda b: (0, 0))",
        (T + "test_lanes.py",)),
    "pair_block_down_mask_with_diagonal": Mutation(  # R_j . d_j counted on top of the own column
        S + "derivatives.py",
        "np.tile(anc.T - np.eye(model.n), 3) * _pairs(R, D)",
        "np.tile(anc.T, 3) * _pairs(R, D)",
        (T + "test_derivatives.py::test_analytic_derivatives",)),
    "segment_scan_carry_stale": Mutation(  # every link of a scanned segment sees its start
        S + "tree.py",
        "        out = step(prev, x)\n        return out, out",
        "        out = step(prev, x)\n        return prev, out",
        (T + "test_dynamics.py::test_scan_walk_matches_loop_walk",)),
    "segment_scan_backward_drops_children": Mutation(  # no child in a segment reaches its parent
        S + "tree.py",
        "    def body(acc, x):\n        return step(acc, x)[::-1]",
        "    def body(acc, x):\n        return acc, step(acc, x)[0]",
        (T + "test_dynamics.py::test_scan_walk_matches_loop_walk",)),
    "segment_scan_branch_addend_dropped": Mutation(  # children of other segments never add up
        S + "tree.py",
        "return step(jax.tree.map(jnp.add, acc, extra), x)[::-1]",
        "return step(acc, x)[::-1]",
        (T + "test_dynamics.py::test_scan_walk_matches_loop_walk",)),
    "segment_scan_starts_at_segment_head": Mutation(  # a branch starts from its parent segment's head
        S + "tree.py",
        "_index(outs[where[p][0]], where[p][1])",
        "_index(outs[where[p][0]], 0)",
        (T + "test_dynamics.py::test_scan_walk_matches_loop_walk",)),
    "buffered_scan_reads_own_slot": Mutation(  # the buffered forward scan reads the link's own slot
        S + "tree.py",
        "out = step(_index(buf, p), x)",
        "out = step(_index(buf, i), x)",
        (T + "test_dynamics.py::test_scan_walk_of_a_bushy_tree_matches_loop_walk",)),
    "lanes_pallas_cut_rows_reversed": Mutation(  # a piece's rows read back in reverse order
        S + "lanes.py",
        "home.update({v: ((\"piece\", p, d), r) for d, vs in ex.items() for r, v in enumerate(vs)})",
        "home.update({v: ((\"piece\", p, d), len(vs) - 1 - r) for d, vs in ex.items() for r, v in enumerate(vs)})",
        (T + "test_lanes.py::test_pallas_cuts_carry_booleans_integers_and_inputs",
         T + "test_lanes.py::test_pallas_kernel_in_the_interpreter_equals_the_vmapped_pass")),
    "lanes_pallas_store_every_value_in_row_zero": Mutation(  # exports overwrite one row
        S + "lanes.py",
        "out[r, :] = o.astype(out.dtype)",
        "out[0, :] = o.astype(out.dtype)",
        (T + "test_lanes.py::test_pallas_kernel_in_the_interpreter_equals_the_vmapped_pass",)),
    "closed_kinematic_curvature_dropped": Mutation(  # closed chains' curvature term K
        S + "closed_derivatives.py",
        "H = t.E.T @ C @ t.E + cross + cross.T + kinematic_curvature(dyn, t, t.D_red.T @ nu, lam)",
        "H = t.E.T @ C @ t.E + cross + cross.T",
        (T + "test_problem.py::test_closed_chain_cost_hessian_shares_terms_exactly",)),
    "first_derivatives_factor_2": Mutation(  # dtau/dx's masked products doubled
        S + "derivatives.py",
        "dtau = _tree_products(model, jnp.concatenate([PG, -PB], -1)",
        "dtau = 2.0 * _tree_products(model, jnp.concatenate([PG, -PB], -1)",
        (T + "test_derivatives.py",)),
    "first_derivatives_factor_2/mujoco_fd": Mutation(
        S + "derivatives.py",
        "dtau = _tree_products(model, jnp.concatenate([PG, -PB], -1)",
        "dtau = 2.0 * _tree_products(model, jnp.concatenate([PG, -PB], -1)",
        (T + "test_derivatives.py::test_first_derivatives_match_mujoco_inverse_fd",)),
    # --- splines
    "spline_basis_swapped": Mutation(  # Cox-de Boor's left/right coefficients exchanged
        S + "spline.py",
        "tables.append(left * prev[:, :-1] + right * prev[:, 1:])",
        "tables.append(right * prev[:, :-1] + left * prev[:, 1:])",
        (T + "test_spline.py", T + "test_problem.py")),
    # --- URDF loading
    "urdf_rpy_ignored": Mutation(  # inertial and fixed-joint origins lose their rotation
        S + "mjcf.py",
        "T[:3, :3] = np.array([[cy * cp,",
        "T[:3, :3] = np.eye(3) + 0 * np.array([[cy * cp,",
        (T + "test_robots.py",)),
    # --- replay and rendering
    "replay_rk4_weights": Mutation(  # RK4 with the midpoint stages weighted 1 instead of 2
        S + "replay.py",
        "q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)",
        "q + dt / 6 * (k1q + k2q + 3 * k3q + k4q)",
        (T + "test_replay.py",)),
    "render_no_ghost": Mutation(  # the initial guess's geoms never added to the scene
        S + "render.py",
        "            if len(datas) > 1:",
        "            if len(datas) > 9:",
        (T + "test_render.py",)),
    "replay_fixed_step": Mutation(  # the step no longer shortened for stiff joint damping
        S + "replay.py",
        "max(steps, int(np.ceil(r.duration() * rate / _RK4_STEP)))",
        "steps",
        (T + "test_replay.py",)),
    # --- the program store
    "store_ignores_static_args": Mutation(  # max_iter etc. left out of the key
        S + "cache.py",
        "repr(sorted(static.items())), repr(config.jax_enable_x64),",
        "repr(config.jax_enable_x64),",
        (T + "test_cache.py",)),
    "store_ignores_structure": Mutation(  # the pytree's static data left out of the key
        S + "cache.py",
        'return f"{name}[{_plain(aux)}]({kids})"',
        'return f"{name}({kids})"',
        (T + "test_cache.py",)),
    "store_keys_callables_by_name": Mutation(  # a cost term keyed by its name, not refused
        S + "cache.py",
        "    raise _Unstorable(type(value).__name__)\n",
        "    if callable(value):\n        return getattr(value, '__qualname__', '?')\n"
        "    raise _Unstorable(type(value).__name__)\n",
        (T + "test_cache.py",)),
    "cross_component_sign": Mutation(  # the first component of a x b with its sign flipped
        S + "lie.py",
        "[a1 * b2 - a2 * b1, a2 * b0 - a0 * b2",
        "[a2 * b1 - a1 * b2, a2 * b0 - a0 * b2",
        (T + "test_lie.py::test_cross_is_the_cross_product_along_any_axis",)),
    "sampled_torques_unguarded": Mutation(  # torques where the loops failed to close, not NaN
        S + "closed_dynamics.py",
        "tau = self.guard(q, Jp, P @ self.reduced_torques(q, qd, qdd), status=status)[0]",
        "tau = P @ self.reduced_torques(q, qd, qdd)",
        (T + "test_closed_dynamics.py::test_torques_and_state_share_one_dependent_solve",)),
    "sample_solves_twice": Mutation(  # the sampled state from a second dependent solve
        S + "closed_dynamics.py",
        "return tau, (q, qd, qdd, status)",
        "return tau, self.full_state(qa, qd_a, qdd_a)",
        (T + "test_closed_dynamics.py::test_torques_and_state_share_one_dependent_solve",)),
    "exp_translation_term": Mutation(  # J_l(w) v loses its [w]^2 term
        S + "lie.py",
        "p = v + B[..., None] * cross(w, v) + C[..., None] * _hat2_apply(w, v)",
        "p = v + B[..., None] * cross(w, v)",
        (T + "test_lie.py::test_exp_matches_scipy_expm",)),
}


def copy_repo(dest: Path) -> Path:
    root = dest / "repo"
    shutil.copytree(REPO, root, ignore=IGNORE, symlinks=True)
    return root


def env_for(root: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("PYTEST_ADDOPTS", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def check_import(root: Path, file: str, new: str | None) -> None:
    """``import lie_opt`` in ``root`` must give root's package, and the module of ``file`` must
    be root's file (holding ``new`` when given)."""
    module = file[:-3].replace("/", ".")
    code = (
        "import importlib, inspect, sys, lie_opt\n"
        f"m = importlib.import_module({module!r})\n"
        "print(lie_opt.__file__); print(m.__file__)\n"
        f"new = {new!r}\n"
        "sys.exit(0 if new is None or new in inspect.getsource(m) else 3)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env=env_for(root),
                         capture_output=True, text=True, timeout=300)
    paths = out.stdout.split()
    if out.returncode != 0 or len(paths) != 2:
        raise RuntimeError(f"import check failed (rc {out.returncode}): {out.stderr[-2000:]}")
    for p in paths:
        if not Path(p).resolve().is_relative_to(root.resolve()):
            raise RuntimeError(f"import lie_opt resolved to {p}, not to the copy {root}")


def run_pytest(root: Path, tests, timeout: float) -> tuple[int, str, float]:
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-rfE", "-n", "0", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        out = subprocess.run(cmd, cwd=root, env=env_for(root), capture_output=True, text=True,
                             timeout=timeout)
        rc, text = out.returncode, out.stdout + out.stderr
    except subprocess.TimeoutExpired as e:
        rc, text = -1, f"timeout after {timeout} s\n{e.stdout or ''}"
    return rc, text, time.perf_counter() - t0


def first_failure(output: str) -> str | None:
    m = re.search(r"^(?:FAILED|ERROR) (\S+)", output, re.M)
    return m.group(1) if m else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run these mutations only")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--timeout", type=float, default=3600, help="seconds per pytest run")
    ap.add_argument("--log-dir", type=Path, help="write each mutation's pytest output there")
    ap.add_argument("--no-confirm", action="store_true",
                    help="do not re-run the first failing test on an unmutated copy")
    args = ap.parse_args(argv)
    if args.list:
        for name, m in MUTATIONS.items():
            print(f"{name:50s} {m.file}  ->  {' '.join(m.tests)}")
        return 0
    names = args.only or list(MUTATIONS)
    unknown = [n for n in names if n not in MUTATIONS]
    if unknown:
        ap.error(f"unknown mutations {unknown}; see --list")

    rows, clean_root = [], None
    with tempfile.TemporaryDirectory(prefix="lie_opt_mutants_") as tmp:
        tmp = Path(tmp)
        for name in names:
            m = MUTATIONS[name]
            work = tmp / name.replace("/", "__")
            work.mkdir()
            root = copy_repo(work)
            target = root / m.file
            text = target.read_text()
            count = text.count(m.old)
            if count != 1:
                rows.append((name, "ERROR", f"pattern found {count} times in {m.file}", 0.0))
                print(f"[{name}] ERROR: pattern found {count} times in {m.file}", flush=True)
                shutil.rmtree(work)
                continue
            target.write_text(text.replace(m.old, m.new))
            try:
                check_import(root, m.file, m.new)
            except RuntimeError as e:
                rows.append((name, "ERROR", str(e), 0.0))
                print(f"[{name}] ERROR: {e}", flush=True)
                shutil.rmtree(work)
                continue
            print(f"[{name}] running {' '.join(m.tests)} ...", flush=True)
            rc, out, secs = run_pytest(root, m.tests, args.timeout)
            if args.log_dir:
                args.log_dir.mkdir(parents=True, exist_ok=True)
                (args.log_dir / (name.replace("/", "__") + ".log")).write_text(out)
            if rc == 0:
                verdict, detail = "survived", "all selected tests passed"
            elif rc == 1:
                verdict, detail = "caught", first_failure(out) or "(no failing test named)"
            else:
                verdict, detail = "ERROR", f"pytest exit {rc}: {out.strip().splitlines()[-1:] }"
            if verdict == "caught" and not args.no_confirm and first_failure(out):
                if clean_root is None:
                    (tmp / "_clean").mkdir()
                    clean_root = copy_repo(tmp / "_clean")
                    check_import(clean_root, m.file, None)
                crc, cout, _ = run_pytest(clean_root, [first_failure(out)], args.timeout)
                if crc != 0:
                    verdict, detail = "ERROR", f"{detail} also fails unmutated (exit {crc})"
            rows.append((name, verdict, detail, secs))
            print(f"[{name}] {verdict}: {detail} ({secs:.0f} s)", flush=True)
            shutil.rmtree(work)

    width = max(len(r[0]) for r in rows)
    print()
    print(f"{'mutation':{width}s}  {'result':8s}  {'time':>6s}  first failing test")
    for name, verdict, detail, secs in rows:
        print(f"{name:{width}s}  {verdict:8s}  {secs:5.0f}s  {detail}")
    return 0 if all(r[1] == "caught" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
