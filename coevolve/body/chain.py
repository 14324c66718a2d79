"""Chains of identical cylinders whose bauplan evolves (paper §5, Table 1; docs/bodies.md).

Elements: a torso plus N segments behind it (bbody1..N) and N in front (fbody1..N). Following the
paper where it is explicit (and the released code is not): every element, torso included, is 0.5 m
long with radius 0.05 m and the same density; each element's default angle is relative to the
previous element; angles vary by ±135° and joint limits by ±180° (Table 1). Gene order and the
start height come from the released code.
"""

from __future__ import annotations

import math

from coevolve.body.base import Body
from coevolve.body.genes import Gene, relative
from coevolve.body.mjcf import LOCOMOTOR_HEAD, Point, capsule, document, hinge, nest, root_joints

RATE = 0.5
LENGTH, RADIUS = 0.5, 0.05
ANGLE = 0.75 * math.pi  # ±135°
LIMIT = math.pi  # ±180°
START_Z = 0.3  # the lowest joint or end point starts at this height
DAMPING, STIFFNESS = 3.0, 180.0
# the regenerated-locomotor defaults, with every element of the same density
HEAD = [line.replace('contype="1"', 'contype="1" density="1000"') for line in LOCOMOTOR_HEAD]


def _segment_genes(name: str, rate: float, angle: float, limit: float) -> tuple[Gene, ...]:
    return (
        Gene(f"{name}_limit_a", 0.0, limit, "rad"),
        Gene(f"{name}_limit_b", 0.0, limit, "rad"),
        Gene(f"{name}_angle", 0.0, angle, "rad"),
        relative(f"{name}_length", LENGTH, rate),
        relative(f"{name}_radius", RADIUS, rate),
    )


def segment_names(side_segments: int) -> list[str]:
    """Back segments first, then front ones (the released gene and contact order)."""
    n = range(1, side_segments + 1)
    return [f"bbody{i}" for i in n] + [f"fbody{i}" for i in n]


def chain_genes(side_segments: int, rate: float = RATE, angle: float = ANGLE,
                limit: float = LIMIT) -> tuple[Gene, ...]:
    return (
        relative("torso_length", LENGTH, rate),
        relative("torso_radius", RADIUS, rate),
        *(g for name in segment_names(side_segments)
          for g in _segment_genes(name, rate, angle, limit)),
    )


class Chain(Body):
    """A chain of 2·N + 1 elements; subclasses fix N."""

    side_segments: int

    def __init__(self, squash: str = "tanh", change_rate: float = RATE,
                 angle_range: float = ANGLE, limit_range: float = LIMIT) -> None:
        self.rate, self.angle_range, self.limit_range = change_rate, angle_range, limit_range
        super().__init__(squash)

    def make_genes(self) -> tuple[Gene, ...]:
        return chain_genes(self.side_segments, self.rate, self.angle_range, self.limit_range)

    def build(self, v: dict[str, float]) -> tuple[str, float]:
        half = v["torso_length"] / 2.0
        sides = {"b": (-half, math.pi), "f": (half, 0.0)}
        points: dict[str, list[Point]] = {}
        for side, (x, direction) in sides.items():
            chain = [(x, 0.0)]
            for name in self._side_names(side):
                direction += v[f"{name}_angle"]  # relative to the previous element
                length = v[f"{name}_length"]
                px, pz = chain[-1]
                chain.append((px + length * math.cos(direction), pz + length * math.sin(direction)))
            points[side] = chain
        lift = START_Z - min(z for chain in points.values() for _, z in chain)
        torso = [*root_joints(),
                 capsule("torso", (-half, lift), (half, lift), v["torso_radius"])]
        limbs = []
        for side, chain in points.items():
            up = [(px, pz + lift) for px, pz in chain]
            bodies = [
                (name, [
                    hinge(name, up[i], *sorted((v[f"{name}_limit_a"], v[f"{name}_limit_b"])),
                          extra=f' damping="{DAMPING}" stiffness="{STIFFNESS}"'),
                    capsule(name, up[i], up[i + 1], v[f"{name}_radius"]),
                ])
                for i, name in enumerate(self._side_names(side))
            ]
            limbs.append(nest(bodies, depth=3))
        return document(self.robot, HEAD, torso, limbs), 0.0

    def _side_names(self, side: str) -> list[str]:
        return [f"{side}body{i}" for i in range(1, self.side_segments + 1)]


class Chain7(Chain):
    robot = "chain7"
    side_segments = 3


class Chain13(Chain):
    robot = "chain13"
    side_segments = 6
