"""Why a solve stopped, or why a closed-chain sample failed: one enumeration that carries its
messages (docs/optimization.md §4)."""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    """A solve's outcome (an int32 in results; ``Status(int(r.status))`` names it).

    The closure codes also label single closed-chain samples (``CONVERGED``: the loops closed).
    Each member's ``message`` says what it means.
    """

    message: str

    def __new__(cls, value: int, message: str) -> "Status":
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj.message = message
        return obj

    RUNNING = -1, "still iterating"
    CONVERGED = 0, "converged"
    MAX_ITERATIONS = 1, "reached max_iter before the gradient tolerance"
    LINE_SEARCH_FAILED = 2, "the line search found no decrease along the search direction"
    NON_FINITE = 3, "the cost or gradient became NaN or inf (bad start/goal or model numbers?)"
    SINGULAR_CLOSURE = 4, (
        "a loop closure is at an actuator singularity (the dependent joints' constraint "
        "Jacobian is singular)"
    )
    CLOSURE_NOT_CONVERGED = 5, (
        "a loop closure could not be solved (unreachable configuration or another assembly "
        "branch)"
    )
    INVALID_INPUT = 6, "the problem's data is invalid (e.g. a non-positive duration)"
