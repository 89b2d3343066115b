"""corridornav - formal analysis and control design for sonar-based corridor navigation.

The top-level names are the nouns a user meets; the work lives in the four layers
``corridornav.analysis``, ``corridornav.design``, ``corridornav.sim`` and ``corridornav.verification``.
"""

from ._version import __version__
from .analysis import Claim, GainSet, Limits, closed_loop_nlsys, commands, load_gains
from .design import RobotProfile, load_robot
from .verification import Report, verify

__all__ = ["Claim", "GainSet", "Limits", "Report", "RobotProfile", "__version__", "closed_loop_nlsys", "commands",
           "load_gains", "load_robot", "verify"]
