"""Bodies: each robot's genes, their physical meaning, and the MJCF they build.

Knows nothing of pybullet or evolution.
"""

from __future__ import annotations

from coevolve.body.base import Body, BodyPlan
from coevolve.body.chain import Chain, Chain7, Chain13
from coevolve.body.cheetah import Cheetah
from coevolve.body.genes import SQUASHES, Gene, squash
from coevolve.body.walker import Walker

BODIES: dict[str, type[Body]] = {b.robot: b for b in (Walker, Cheetah, Chain7, Chain13)}
ROBOTS: tuple[str, ...] = tuple(BODIES)


def make_body(robot: str, squash: str = "tanh", **options: float) -> Body:
    """The body of `robot` (options: its variation ranges), or one clear error."""
    try:
        cls = BODIES[robot]
    except KeyError:
        raise ValueError(f"unknown robot {robot!r}; allowed: {', '.join(ROBOTS)}") from None
    try:
        return cls(squash, **options)
    except TypeError as err:
        raise ValueError(f"{robot}: bad body options {options}: {err}") from None


__all__ = [
    "BODIES", "ROBOTS", "SQUASHES", "Body", "BodyPlan", "Chain", "Chain7", "Chain13", "Cheetah",
    "Gene", "Walker", "make_body", "squash",
]
