"""What analysis knows of a robot or a condition: its label, colour, place in every table and
figure, and (for a robot) which figures and which comparisons the paper gives it.

`robot_display` and `condition_display` are the only places that spell a robot's or a
condition's name: every table, figure and report asks them. A robot or condition they do not
know (a plugin's) still gets a label (its name), a colour (a spare one of the palette, chosen
from its name so it does not depend on what else is drawn), a place after the paper's ones
(by name), the hand-designed-bauplan figures (2, 3, 4, 5) and every pair of its conditions
compared. Pointing these two functions at a registry of robots and conditions is all a plugin
needs to be shown its own way.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import seaborn as sns

RGB = tuple[float, float, float]
_PALETTE: list[RGB] = [tuple(c) for c in sns.color_palette("colorblind")]  # type: ignore[misc]
UNKNOWN_ORDER = 99  # robots and conditions analysis does not know come after the paper's

#: The paper's three conditions and its three comparisons of them (a vs b: "is a different
#: from b"); a hand-designed-bauplan robot of the paper is compared on all three.
PAPER_CONDITIONS = ("fixed", "coevolving", "pre_evolved")
THREE_WAY = (("coevolving", "fixed"), ("coevolving", "pre_evolved"), ("pre_evolved", "fixed"))
CHAINS = (("coevolving", "pre_evolved"),)  # the paper runs no fixed chains


@dataclass(frozen=True)
class RobotDisplay:
    """How one robot is shown. `evolved_bauplan`: its bauplan evolves (the chains: Figures 6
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


_ROBOTS = {
    r.name: r for r in (
        RobotDisplay("walker", "Walker2D", _PALETTE[4], 0, comparisons=THREE_WAY,
                     picture=(150, 190)),  # walkers are tall, chains long
        RobotDisplay("cheetah", "HalfCheetah", _PALETTE[1], 1, comparisons=THREE_WAY),
        RobotDisplay("chain7", "7-element chain", _PALETTE[9], 2, evolved_bauplan=True,
                     comparisons=CHAINS, picture=(260, 160)),
        RobotDisplay("chain13", "13-element chain", _PALETTE[0], 3, evolved_bauplan=True,  # blues
                     comparisons=CHAINS, picture=(300, 160)),
    )
}
_CONDITIONS = {
    c.name: c for c in (
        ConditionDisplay("fixed", "fixed", _PALETTE[0], 0, paper=True),
        ConditionDisplay("coevolving", "co-evolving", _PALETTE[3], 1, paper=True),
        ConditionDisplay("pre_evolved", "pre-evolved", _PALETTE[2], 2, paper=True),
    )
}


def _spare_color(name: str, taken: Iterable[RGB]) -> RGB:
    """A palette colour no known robot or condition uses, picked by the name's checksum."""
    used = set(taken)
    spare = [c for c in _PALETTE if c not in used]
    return spare[zlib.crc32(name.encode()) % len(spare)]


def robot_display(name: str) -> RobotDisplay:
    """The one source of a robot's display facts; an unknown robot gets defaults, never an
    error. Not cached: a registry pointed to here may learn robots while analysis runs."""
    if name in _ROBOTS:
        return _ROBOTS[name]
    return RobotDisplay(name, name, _spare_color(name, (r.color for r in _ROBOTS.values())),
                        UNKNOWN_ORDER)


def condition_display(name: str) -> ConditionDisplay:
    """The one source of a condition's display facts; an unknown condition gets defaults."""
    if name in _CONDITIONS:
        return _CONDITIONS[name]
    return ConditionDisplay(name, name, _spare_color(name, (c.color for c in
                                                            _CONDITIONS.values())),
                            UNKNOWN_ORDER)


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
