"""``python -m lie_opt``: the ``lie-opt`` command."""

import sys

from lie_opt._src.cli import main

sys.exit(main())
