"""What analysis knows of a robot or a condition: its label, colour, place in every table and
figure, and (for a robot) which figures and which comparisons it gets.

`robot_display` and `condition_display` are the only places analysis asks: every table, figure
and report goes through them. They read the registries (`coevolve.robots`,
`coevolve.evolution.conditions`: label, colour, picture size, whether a body is a chain whose
bauplan evolves), and add the paper's design, which no registration holds: the order of its
robots and conditions and each robot's family of comparisons. A robot or condition no package
registers (runs read from elsewhere) still gets a label (its name), a colour (a spare one of the
palette, chosen from its name so that it does not depend on what else is drawn), a place after
the paper's ones (by name), the hand-designed-bauplan figures (2, 3, 4, 5) and every pair of its
conditions compared.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import matplotlib.colors
import seaborn as sns

RGB = tuple[float, float, float]
_PALETTE: list[RGB] = [tuple(c) for c in sns.color_palette("colorblind")]  # type: ignore[misc]
UNKNOWN_ORDER = 99  # robots and conditions the paper does not have come after its own

#: The paper's three conditions, in its order, and its two families of comparisons (a vs b:
#: "is a different from b"), each robot's one Bonferroni family.
PAPER_CONDITIONS = ("fixed", "coevolving", "pre_evolved")
THREE_WAY = (("coevolving", "fixed"), ("coevolving", "pre_evolved"), ("pre_evolved", "fixed"))
CHAINS = (("coevolving", "pre_evolved"),)  # the paper runs no fixed chains
#: The paper's robots, in its order, with their families (its design, not their registration).
PAPER_ROBOTS = {"walker": THREE_WAY, "cheetah": THREE_WAY, "chain7": CHAINS, "chain13": CHAINS}


@dataclass(frozen=True)
class RobotDisplay:
    """How one robot is shown. `evolved_bauplan`: its bauplan evolves (a chain: Figures 6
    and 7), else it is hand-designed (Figures 2, 4 and 5). `comparisons`: the paper's family of
    comparisons for it, None for a robot the paper does not have (then every pair of its
    conditions). `picture`: the size (pixels) of one of its bodies in Figures 5 and 7."""

    name: str
    label: str
    color: RGB
    order: int
    evolved_bauplan: bool = False
    comparisons: tuple[tuple[str, str], ...] | None = None
    picture: tuple[int, int] = (240, 160)


@dataclass(frozen=True)
class ConditionDisplay:
    """How one condition is shown; `paper`: one of the paper's three conditions."""

    name: str
    label: str
    color: RGB
    order: int
    paper: bool = False


def _spare_color(name: str, taken: Iterable[RGB]) -> RGB:
    """A palette colour nothing registered uses, picked by the name's checksum."""
    used = set(taken)
    spare = [c for c in _PALETTE if c not in used] or _PALETTE
    return spare[zlib.crc32(name.encode()) % len(spare)]


def _rgb(colour: str) -> RGB:
    return tuple(float(x) for x in matplotlib.colors.to_rgb(colour))  # type: ignore[return-value]


def _order(name: str, paper: Iterable[str]) -> int:
    return list(paper).index(name) if name in paper else UNKNOWN_ORDER


def robot_display(name: str) -> RobotDisplay:
    """The one source of a robot's display facts; an unknown robot gets defaults, never an
    error. Not cached: the registry may learn robots while analysis runs."""
    from coevolve import robots
    from coevolve.body import Chain

    registered = robots.robot(name) if name in robots.ROBOTS else None
    taken = [_rgb(r.colour) for r in robots.ROBOTS if r.colour]
    if registered is None:
        return RobotDisplay(name, name, _spare_color(name, taken), _order(name, PAPER_ROBOTS),
                            comparisons=PAPER_ROBOTS.get(name))
    return RobotDisplay(
        name, registered.label,
        _rgb(registered.colour) if registered.colour else _spare_color(name, taken),
        _order(name, PAPER_ROBOTS), evolved_bauplan=issubclass(registered.body, Chain),
        comparisons=PAPER_ROBOTS.get(name), picture=registered.picture)


def condition_display(name: str) -> ConditionDisplay:
    """The one source of a condition's display facts; an unknown condition gets defaults."""
    from coevolve.evolution import conditions

    registered = conditions.condition(name) if name in conditions.CONDITIONS else None
    taken = [_rgb(c.colour) for c in conditions.CONDITIONS if c.colour]
    color = (_rgb(registered.colour) if registered is not None and registered.colour
             else _spare_color(name, taken))
    return ConditionDisplay(name, registered.label if registered is not None else name, color,
                            _order(name, PAPER_CONDITIONS), paper=name in PAPER_CONDITIONS)


def robot_label(robot: str) -> str:
    return robot_display(robot).label


def label(condition: str) -> str:
    """A condition's label ('co-evolving')."""
    return condition_display(condition).label


def robot_sort_key(robot: str) -> tuple[int, str]:
    """The paper's order (walker, cheetah, chain7, chain13), then any other robot by name."""
    return robot_display(robot).order, robot


def condition_sort_key(condition: str) -> tuple[int, str]:
    """fixed, co-evolving, pre-evolved, then any other condition by name."""
    return condition_display(condition).order, condition


def ordered_robots(robots: Iterable[object]) -> list[str]:
    """The distinct robots of `robots` (missing values dropped) in display order."""
    return sorted({str(r) for r in robots if isinstance(r, str)}, key=robot_sort_key)


def ordered_conditions(conditions: Iterable[object]) -> list[str]:
    """The distinct conditions of `conditions` (missing values dropped) in display order."""
    return sorted({str(c) for c in conditions if isinstance(c, str)}, key=condition_sort_key)
