"""corridornav.design - what a user deploys and how its constants are chosen.

Layer 2: robot profiles, gain sets for a robot, the controller stack and the tuners.
"""

from .interface import MODES, BatchController, Command, Observation, TrueStateController, saturate
from .robot import OdometryModel, RobotProfile, SonarRing, builtin_robots, load_robot, robot_from_dict

__all__ = [
    "MODES",
    "BatchController",
    "Command",
    "Observation",
    "OdometryModel",
    "RobotProfile",
    "SonarRing",
    "TrueStateController",
    "builtin_robots",
    "load_robot",
    "robot_from_dict",
    "saturate",
]
