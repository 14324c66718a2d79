"""The robots: each a body (its genes), a task (its episode rules) and how figures show it,
registered under a name (coevolve.registry; entry-point group `coevolve.robots`).

Everything else asks here: the config's allowed names and motor counts, the body options a robot
config passes, the worker's body and task, the analysis' labels. The paper's four robots are
registered below, exactly as a plugin registers its own (pyproject.toml's entry points).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from coevolve.body import Body, Chain7, Chain13, Cheetah, Walker
from coevolve.body.chain import segment_names
from coevolve.registry import PluginError, Registry
from coevolve.world import Simulator, Task, WorldSettings

# the keys of a robot config that vary the body (the rest are the task's); a plugin body takes
# its own under robot.options
PAPER_BODY_KEYS = ("change_rate", "angle_range", "limit_range", "start_lift")


@dataclass(frozen=True)
class Robot:
    """A robot a run can evolve: `body(squash, **options)` builds its body, `task` is its
    default episode rules (the config's robot group may change their numbers)."""

    name: str  # the config's robot.name and the run directories' first level
    body: type[Body]
    task: Task
    label: str  # in figures and tables: 'Walker2D'
    picture: tuple[int, int] = (240, 160)  # pixels of one body in a figure of bodies
    colour: str | None = None  # where robots share a figure ('#cc78bc'); None: a spare one

    @property
    def n_motors(self) -> int:
        return self.task.n_actions

    @property
    def option_names(self) -> tuple[str, ...]:
        """The keyword options the body class takes (its variation ranges)."""
        params = inspect.signature(self.body.__init__).parameters
        return tuple(n for n, p in params.items() if n not in ("self", "squash")
                     and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))

    def make_body(self, squash: str = "tanh", **options: float) -> Body:
        """The body with these variation ranges, or one message naming the robot and option."""
        unknown = [k for k in options if k not in self.option_names]
        if unknown:
            raise ValueError(f"{self.name}: its body takes no option {', '.join(unknown)}; it "
                             f"takes {', '.join(self.option_names) or 'none'}")
        return self.body(squash, **options)


def _lacks(robot: Robot) -> list[str]:
    """What a registered robot lacks, for the registry's message."""
    out = []
    if not (isinstance(robot.body, type) and issubclass(robot.body, Body)):
        out.append(f"has body {robot.body!r}, not a subclass of coevolve.body.Body")
    elif getattr(robot.body, "robot", None) != robot.name:
        out.append(f"has a body class whose robot is {getattr(robot.body, 'robot', None)!r}")
    if not isinstance(robot.task, Task):
        out.append(f"has task {robot.task!r}, not a coevolve.world.Task")
    elif robot.task.robot != robot.name:
        out.append(f"has the task of {robot.task.robot!r}")
    if not robot.label:
        out.append("has no label (its name in figures)")
    return out


ROBOTS: Registry[Robot] = Registry("robot", "coevolve.robots", Robot, _lacks)


robot = ROBOTS.get  # the robot registered under a name, or one message listing them
names = ROBOTS.names


def make_body(name: str, squash: str = "tanh", **options: float) -> Body:
    """The body of robot `name` (options: its variation ranges), or one clear error."""
    try:
        return robot(name).make_body(squash, **options)
    except PluginError as err:
        raise ValueError(str(err)) from None


def body_options(config: Mapping[str, Any]) -> tuple[tuple[str, float], ...]:
    """A robot config's body options: the paper's variation keys that are set, then a plugin
    body's own (robot.options), in that order (the order records and checkpoints keep)."""
    paper = [(k, float(config[k])) for k in PAPER_BODY_KEYS if config.get(k) is not None]
    own = [(k, v) for k, v in (config.get("options") or {}).items()]
    return tuple(paper + own)


def simulator(name: str, settings: WorldSettings | None = None, squash: str = "tanh",
              camera: bool = True, **options: float) -> Simulator:
    """A simulator of robot `name` with its default task."""
    return Simulator(make_body(name, squash, **options), settings, task=robot(name).task,
                     camera=camera)


# ------------------------------------------------------------------------ the paper's robots
def _chain(name: str, side_segments: int, energy: float) -> Task:
    elements = ("torso", *segment_names(side_segments))
    return Task(name, power=0.9, motor_coefs=(100.0,) * (2 * side_segments),
                contact_links=elements, floor_penalty=0.1, energy_coef=energy,
                body_speed_penalty=True)


WALKER = Robot(
    "walker", Walker,
    # both feet at 30: the released code's 100 for the left foot is a string-compare bug
    Task("walker", power=0.4, motor_coefs=(100.0, 100.0, 30.0, 100.0, 100.0, 30.0),
         contact_links=("foot", "foot_left"), min_height=0.8, max_pitch=1.0),
    label="Walker2D", picture=(150, 190), colour="#cc78bc")
CHEETAH = Robot(
    "cheetah", Cheetah,
    # the paper ends the episode when head, torso, thighs or shins touch the ground; head and
    # torso are one link
    Task("cheetah", power=0.9, motor_coefs=(120.0, 90.0, 60.0, 140.0, 60.0, 30.0),
         contact_links=("ffoot", "fshin", "fthigh", "bfoot", "bshin", "bthigh"),
         fall_links=("torso", "bthigh", "bshin", "fthigh", "fshin"),
         min_height=0.3, max_pitch=1.0, limit_penalty=0.1),
    label="HalfCheetah", picture=(240, 160), colour="#de8f05")
CHAIN7 = Robot("chain7", Chain7, _chain("chain7", 3, 0.001), label="7-element chain",
               picture=(260, 160), colour="#56b4e9")  # the chains: blues
CHAIN13 = Robot("chain13", Chain13, _chain("chain13", 6, 0.002), label="13-element chain",
                picture=(300, 160), colour="#0173b2")
