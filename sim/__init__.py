"""corridornav.sim - the world around the robot: maps, sensors, plant, closed-loop runs, pictures.

Layer 3 (imports analysis and design only).

- :class:`Scenario`, :func:`load_scenario`, :func:`builtin_scenarios`: maps and tasks (TOML);
- :class:`SonarOptions`, :class:`SonarModel`: the sonar ring (beam, specular limit, firing, noise);
- :class:`Odometry`: encoder-level odometry errors;
- :func:`simulate`, :func:`simulate_batch`, :class:`SimOptions`, :class:`SonarFault`: the closed loop;
- :func:`simulate_ideal`: the continuous closed loop of eq. (4) for many initial conditions at once;
- :class:`SimResult`, :class:`BatchResult`: results (npz + JSON);
- :func:`plot_run`, :func:`animate_run`, :func:`plot_batch`: pictures.
"""

from .ideal import simulate_ideal
from .odometry import Odometry
from .plot import animate_run, plot_batch, plot_run
from .result import BatchResult, SimResult
from .runner import SimOptions, SonarFault, simulate, simulate_batch
from .sonar import SonarModel, SonarOptions
from .world import ReferenceTracker, Scenario, builtin_scenarios, load_scenario, scenario_from_dict

__all__ = [
    "BatchResult", "Odometry", "ReferenceTracker", "Scenario", "SimOptions", "SimResult", "SonarFault", "SonarModel",
    "SonarOptions", "animate_run", "builtin_scenarios", "load_scenario", "plot_batch", "plot_run", "scenario_from_dict",
    "simulate", "simulate_batch", "simulate_ideal",
]
