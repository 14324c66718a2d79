"""Bodies: each robot's genes, their physical meaning, and the MJCF they build.

Knows nothing of pybullet or evolution. Which robots exist, by name, is coevolve.robots' registry.
"""

from __future__ import annotations

from coevolve.body.base import Body, BodyPlan
from coevolve.body.chain import Chain, Chain7, Chain13
from coevolve.body.cheetah import Cheetah
from coevolve.body.genes import SQUASHES, Gene, squash
from coevolve.body.walker import Walker

__all__ = [
    "SQUASHES", "Body", "BodyPlan", "Chain", "Chain7", "Chain13", "Cheetah", "Gene", "Walker",
    "squash",
]
