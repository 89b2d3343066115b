"""corridornav.design - what a user deploys and how its constants are chosen.

Layer 2: robot profiles, gain sets for a robot, the controller stack and the tuners.
"""

from .errors import DesignInfeasibleError
from .interface import MODES, BatchController, Command, Observation, TrueStateController, saturate
from .robot import OdometryModel, RobotProfile, SonarRing, builtin_robots, load_robot, robot_from_dict
from .avoidance import Avoidance
from .controller import Controller
from .fuzzy import FuzzyCovariance
from .information_filter import DecentralizedInformationFilter
from .sonar_state import SonarState, sonar_state
from .task import Margins, Task, builtin_tasks, load_task, task_from_dict
from .tuning import TuneResult, load_gains_for, tune_gains, write_gains

__all__ = [
    "MODES", "Avoidance", "BatchController", "Command", "Controller", "DecentralizedInformationFilter",
    "DesignInfeasibleError", "FuzzyCovariance", "Margins", "Observation", "OdometryModel", "RobotProfile", "SonarRing",
    "SonarState", "Task", "TrueStateController", "TuneResult", "builtin_robots", "builtin_tasks", "load_gains_for",
    "load_robot", "load_task", "robot_from_dict", "saturate", "sonar_state", "task_from_dict", "tune_gains", "write_gains",
]
