"""HalfCheetah: 34 genes (docs/bodies.md).

As in the released code, the body is regenerated in global coordinates with every limb a capsule
drawn from one joint point to the next; the genes scale the radii, the torso and head lengths, the
(x, z) of each joint point, and the joint limits about their midpoints.

One deliberate difference: the torso geom is written *after* the head geom. PyBullet's importer puts
a link's centre of mass at its last geom, so the released order put the whole torso mass (and the
height used for termination) at the head centre; this order keeps it at the torso centre, as with
`half_cheetah.xml` (docs/fidelity.md).
"""

from __future__ import annotations

import math

from coevolve.body.base import Body
from coevolve.body.genes import Gene, joint_range, relative
from coevolve.body.mjcf import LOCOMOTOR_HEAD, Point, capsule, document, hinge, nest, root_joints

RATE = 0.2
TORSO_Z = 0.7
RADIUS = 0.046
HEAD_LENGTH = math.sqrt(0.08)
FOOT_MASS = 10.0

# name, joint limits, default end point (x, z), damping, stiffness; thigh -> shin -> foot
LIMBS: tuple[tuple[str, tuple[float, float], Point, float, float], ...] = (
    ("bthigh", (-0.52, 1.05), (-0.34, 0.45), 6.0, 240.0),
    ("bshin", (-0.785, 0.785), (-0.62, 0.31), 4.5, 180.0),
    ("bfoot", (-0.4, 0.785), (-0.56, 0.116), 3.0, 120.0),
    ("fthigh", (-1.5, 0.8), (0.36, 0.46), 4.5, 180.0),
    ("fshin", (-1.2, 1.1), (0.49, 0.28), 3.0, 120.0),
    ("ffoot", (-3.1, -0.3), (0.58, 0.14), 1.5, 60.0),
)


def _limb_genes(name: str, limits: tuple[float, float], end: Point,
                rate: float) -> tuple[Gene, ...]:
    return (
        *joint_range(name, *limits, rate),
        relative(f"{name}_end_x", end[0], rate),
        relative(f"{name}_end_z", end[1], rate),
        relative(f"{name}_radius", RADIUS, rate),
    )


def _leg_size(points: list[Point]) -> float:
    """The released code's 'leg size': the sum of the norms of a leg's global joint points."""
    return sum(math.hypot(x, z) for x, z in points)


def _side(side: str) -> list[tuple[str, tuple[float, float], Point, float, float]]:
    return [limb for limb in LIMBS if limb[0][0] == side]


DEFAULT_LEG_SIZE = {side: _leg_size([limb[2] for limb in _side(side)]) for side in "bf"}


class Cheetah(Body):
    robot = "cheetah"

    def __init__(self, squash: str = "tanh", change_rate: float = RATE) -> None:
        self.rate = change_rate
        super().__init__(squash)

    def make_genes(self) -> tuple[Gene, ...]:
        r = self.rate
        return (
            relative("torso_length", 1.0, r),
            relative("torso_radius", RADIUS, r),
            relative("head_radius", RADIUS, r),
            relative("head_length", HEAD_LENGTH, r),
            *(g for name, limits, end, _, _ in LIMBS for g in _limb_genes(name, limits, end, r)),
        )

    def build(self, v: dict[str, float]) -> tuple[str, float]:
        ends = {name: (v[f"{name}_end_x"], v[f"{name}_end_z"]) for name, *_ in LIMBS}
        # a longer leg raises the torso (and with it the termination height), as in the code
        rate = max(
            _leg_size([ends[limb[0]] for limb in _side(side)]) / DEFAULT_LEG_SIZE[side] - 1
            for side in "bf"
        )
        z = TORSO_Z + 0.5 * rate
        half = v["torso_length"] / 2.0
        head = v["head_length"] / math.sqrt(2.0)  # drawn at 45° up and forward
        torso = [
            *root_joints(),
            capsule("head", (half, z), (half + head, z + head), v["head_radius"]),
            capsule("torso", (-half, z), (half, z), v["torso_radius"]),
        ]
        limbs = []
        for side, hip in (("b", (-half, z)), ("f", (half, z))):
            bodies, start = [], hip
            for i, (name, _, _, damping, stiffness) in enumerate(_side(side)):
                rgba = ' rgba="0.9 0.6 0.6 1"' if i else ""
                content = [
                    hinge(name, start, v[f"{name}_lower"], v[f"{name}_upper"],
                          extra=f' damping="{damping}" stiffness="{stiffness}"'),
                    capsule(name, start, ends[name], v[f"{name}_radius"], rgba),
                ]
                if i == 2:
                    content.append(f'<inertial mass="{FOOT_MASS}"/>')
                bodies.append((name, content))
                start = ends[name]
            limbs.append(nest(bodies, depth=3))
        return document("cheetah", LOCOMOTOR_HEAD, torso, limbs), rate
