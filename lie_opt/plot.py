"""Figures and animations of solved movements (matplotlib)."""

from lie_opt._src.plot import Skeleton as Skeleton
from lie_opt._src.plot import animate as animate
from lie_opt._src.plot import convergence_figure as convergence_figure
from lie_opt._src.plot import motion_figure as motion_figure
from lie_opt._src.plot import save as save
from lie_opt._src.plot import skeleton as skeleton
from lie_opt._src.plot import stick_figure_points as stick_figure_points
from lie_opt._src.plot import trajectory_figure as trajectory_figure
