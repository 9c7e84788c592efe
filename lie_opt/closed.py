"""Closed kinematic chains: loop-closure kinematics and the closed-chain dynamics
(docs/closed_chains.md)."""

from lie_opt._src.closed_dynamics import ClosedChainDynamics as ClosedChainDynamics
from lie_opt._src.closure import closure_residual as closure_residual
from lie_opt._src.closure import constraint_jacobian as constraint_jacobian
from lie_opt._src.closure import constraint_jacobian_derivative as constraint_jacobian_derivative
from lie_opt._src.closure import constraint_jacobian_jet as constraint_jacobian_jet
from lie_opt._src.closure import (
    constraint_jacobian_second_derivative as constraint_jacobian_second_derivative,
)
from lie_opt._src.closure import select_rows as select_rows
