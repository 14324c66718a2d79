"""The PyBullet world: one episode of one body under one controller.

Knows what each robot is asked to do (tasks), not what its genes mean.
"""

from coevolve.world.episode import Controller, EpisodeResult, SimulationError, Simulator
from coevolve.world.settings import WorldSettings
from coevolve.world.tasks import TASKS, Task

__all__ = ["TASKS", "Controller", "EpisodeResult", "SimulationError", "Simulator", "Task",
           "WorldSettings"]
