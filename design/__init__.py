"""corridornav.design - what a user deploys and how its constants are chosen.

Layer 2: robot profiles, gain sets for a robot, the controller stack and the tuners.
"""

from .interface import MODES, BatchController, Command, Observation, TrueStateController, saturate
from .robot import OdometryModel, RobotProfile, SonarRing, builtin_robots, load_robot, robot_from_dict
from .avoidance import Avoidance
from .controller import Controller
from .fuzzy import FuzzyCovariance
from .information_filter import DecentralizedInformationFilter
from .sonar_state import SonarState, sonar_state

__all__ = [
    "MODES", "BatchController", "Command", "Observation", "TrueStateController", "saturate","OdometryModel", "RobotProfile", "SonarRing", "builtin_robots", "load_robot", "robot_from_dict",
    "Avoidance", "Controller", "FuzzyCovariance", "DecentralizedInformationFilter", "SonarState", "sonar_state"]
