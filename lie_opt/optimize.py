"""Solvers and their results (docs/optimization.md)."""

from lie_opt._src.solvers import METHODS as METHODS
from lie_opt._src.solvers import History as History
from lie_opt._src.solvers import Result as Result
from lie_opt._src.solvers import SolveError as SolveError
from lie_opt._src.solvers import solve as solve
from lie_opt._src.solvers import multistart_guesses as multistart_guesses
from lie_opt._src.solvers import solve_batch as solve_batch
from lie_opt._src.solvers import solve_multistart as solve_multistart
from lie_opt._src.status import Status as Status
