"""lie_opt: Lie-group recursive dynamics, exact derivatives and Newton-type movement
optimization in JAX (Lee, Kim, Park, Kim, Bobrow, IEEE T-RO 2005).

The implementation lives in ``lie_opt._src``; this module and the public submodules
(``lie``, ``closed``, ``spline``, ``autodiff``, ``optimize``, ``models``, ``robots``, ``plot``, ``render``) re-export
what users may rely on.
"""

from lie_opt import autodiff as autodiff
from lie_opt import closed as closed
from lie_opt import lie as lie
from lie_opt import models as models
from lie_opt import optimize as optimize
from lie_opt import robots as robots
from lie_opt import spline as spline
from lie_opt._src.cache import compiler_options as compiler_options
from lie_opt._src.cache import disable_compilation_cache as disable_compilation_cache
from lie_opt._src.cache import enable_compilation_cache as enable_compilation_cache
from lie_opt._src.closed_dynamics import ClosedChainDynamics as ClosedChainDynamics
from lie_opt._src.derivatives import (
    inverse_dynamics_contracted_hessian as inverse_dynamics_contracted_hessian,
)
from lie_opt._src.derivatives import inverse_dynamics_derivatives as inverse_dynamics_derivatives
from lie_opt._src.derivatives import (
    inverse_dynamics_second_derivatives as inverse_dynamics_second_derivatives,
)
from lie_opt._src.dynamics import bias_torques as bias_torques
from lie_opt._src.dynamics import body_poses as body_poses
from lie_opt._src.dynamics import forward_dynamics as forward_dynamics
from lie_opt._src.dynamics import gravity_torques as gravity_torques
from lie_opt._src.dynamics import inverse_dynamics as inverse_dynamics
from lie_opt._src.dynamics import link_poses as link_poses
from lie_opt._src.dynamics import mass_matrix as mass_matrix
from lie_opt._src.host import reuse_host_memory as reuse_host_memory
from lie_opt._src.interface import Dynamics as Dynamics
from lie_opt._src.lanes import count_lane_ops as count_lane_ops
from lie_opt._src.lanes import fused_vmap as fused_vmap
from lie_opt._src.machine import machine_info as machine_info
from lie_opt._src.mjcf import from_mujoco as from_mujoco
from lie_opt._src.mjcf import load_mjcf as load_mjcf
from lie_opt._src.mjcf import load_urdf as load_urdf
from lie_opt._src.model import LoopClosure as LoopClosure
from lie_opt._src.model import Model as Model
from lie_opt._src.problem import CostTerm as CostTerm
from lie_opt._src.problem import MinEffortProblem as MinEffortProblem
from lie_opt._src.replay import Replay as Replay
from lie_opt._src.replay import replay as replay
from lie_opt._src.solvers import History as History
from lie_opt._src.solvers import Result as Result
from lie_opt._src.solvers import SolveError as SolveError
from lie_opt._src.solvers import solve as solve
from lie_opt._src.solvers import solve_batch as solve_batch
from lie_opt._src.solvers import solve_multistart as solve_multistart
from lie_opt._src.status import Status as Status
from lie_opt._src.tree_dynamics import TreeDynamics as TreeDynamics

__version__ = "0.1.0"


def __getattr__(name: str):
    # Figures need matplotlib (slow to import), rendering an OpenGL context: load on first use.
    if name in ("plot", "render"):
        import importlib

        return importlib.import_module(f"lie_opt.{name}")
    raise AttributeError(f"module 'lie_opt' has no attribute {name!r}")
