"""Clamped B-spline trajectories and their quadrature (docs/trajectories.md)."""

from lie_opt._src.spline import Spline as Spline
from lie_opt._src.spline import basis_at as basis_at
from lie_opt._src.spline import control_points as control_points
from lie_opt._src.spline import evaluate as evaluate
from lie_opt._src.spline import free_basis as free_basis
from lie_opt._src.spline import free_from_control_points as free_from_control_points
from lie_opt._src.spline import linear_guess as linear_guess
from lie_opt._src.spline import make_spline as make_spline
