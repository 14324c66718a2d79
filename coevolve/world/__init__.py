"""The PyBullet world: one episode of one body under one controller.

Knows the rules of an episode (a robot's task), not what its genes mean.
"""

from coevolve.world.episode import Controller, Ending, EpisodeResult, SimulationError, Simulator
from coevolve.world.settings import WorldSettings
from coevolve.world.tasks import Task

__all__ = ["Controller", "Ending", "EpisodeResult", "SimulationError", "Simulator", "Task",
           "WorldSettings"]
