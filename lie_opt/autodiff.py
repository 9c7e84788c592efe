"""Autodiff twins of every analytic derivative pass: the references the analytic passes are
tested against (docs/dynamics.md §7)."""

from lie_opt._src.autodiff import contracted_hessian as contracted_hessian
from lie_opt._src.autodiff import (
    inverse_dynamics_contracted_hessian_autodiff as inverse_dynamics_contracted_hessian_autodiff,
)
from lie_opt._src.autodiff import (
    inverse_dynamics_derivatives_autodiff as inverse_dynamics_derivatives_autodiff,
)
from lie_opt._src.autodiff import (
    inverse_dynamics_second_derivatives_autodiff as inverse_dynamics_second_derivatives_autodiff,
)
from lie_opt._src.autodiff import torques_and_jacobian as torques_and_jacobian
