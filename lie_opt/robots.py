"""Robot descriptions available offline, by name.

    lie_opt.robots.list()          names of the robots installed here (list(installed=False): all)
    lie_opt.robots.load("ur5")     a Model (MJCF or URDF, with the entry's loader options)
    lie_opt.robots.path("ur5")     the description file
    lie_opt.robots.ROBOTS          every entry (package, file, description, options)
"""

from lie_opt._src.robots import ROBOTS as ROBOTS
from lie_opt._src.robots import Robot as Robot
from lie_opt._src.robots import load as load
from lie_opt._src.robots import robot_names as list  # noqa: A001 - the registry's natural verb
from lie_opt._src.robots import robot_path as path

__all__ = ["ROBOTS", "Robot", "list", "load", "path"]
