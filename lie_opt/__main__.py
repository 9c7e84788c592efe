"""``python -m lie_opt``: the ``lie-opt`` command."""

from lie_opt._src.cli import console

console()
