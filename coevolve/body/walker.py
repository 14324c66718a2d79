"""Walker2D: 14 genes, both legs share their values (docs/bodies.md).

All-zero genes rebuild `pybullet_data/mjcf/walker2d.xml`: same structure, numbers and masses.
"""

from __future__ import annotations

from coevolve.body.base import Body
from coevolve.body.genes import Gene, joint_range, relative
from coevolve.body.mjcf import capsule, document, hinge, nest, root_joints

RATE = 0.2
DEFAULT_HEIGHT = 1.35  # torso + thigh + leg of walker2d.xml
HEAD = [
    '<compiler angle="degree" coordinate="global" inertiafromgeom="true"/>',
    "<default>",
    '  <joint armature="0.01" damping=".1" limited="true"/>',
    '  <geom conaffinity="0" condim="3" contype="1" density="1000" friction="0.8 .1 .1" '
    'rgba="0.8 0.6 .4 1"/>',
    "</default>",
    '<option integrator="RK4" timestep="0.002"/>',
]


class Walker(Body):
    robot = "walker"

    def __init__(self, squash: str = "tanh", change_rate: float = RATE,
                 start_lift: float = 0.0) -> None:
        self.rate = change_rate
        self.start_lift = start_lift  # the released code adds 0.1 m when co-evolving only
        super().__init__(squash)

    def make_genes(self) -> tuple[Gene, ...]:
        r = self.rate
        return (
            relative("torso_length", 0.40, r),
            relative("thigh_length", 0.45, r),
            relative("leg_length", 0.50, r),
            relative("foot_length", 0.20, r),
            relative("torso_radius", 0.05, r),
            *joint_range("thigh_joint", -150.0, 0.0, r, unit="deg"),
            relative("thigh_radius", 0.05, r),
            *joint_range("leg_joint", -150.0, 0.0, r, unit="deg"),
            relative("leg_radius", 0.04, r),
            *joint_range("foot_joint", -45.0, 45.0, r, unit="deg"),
            relative("foot_radius", 0.06, r),
        )

    def build(self, v: dict[str, float]) -> tuple[str, float]:
        height = v["torso_length"] + v["thigh_length"] + v["leg_length"]
        top = height + v["foot_length"] / 2.0 + self.start_lift
        hip = top - v["torso_length"]
        knee = hip - v["thigh_length"]
        ankle = knee - v["leg_length"]
        toe = v["foot_length"]
        torso = [*root_joints(' ref="1.25"'),
                 capsule("torso_geom", (0, top), (0, hip), v["torso_radius"])]
        limbs = []
        for sfx in ("", "_left"):
            rgba = ' rgba=".7 .3 .6 1"' if sfx else ""
            segments = (("thigh", hip, (0, knee)), ("leg", knee, (0, ankle)),
                        ("foot", ankle, (toe, ankle)))
            limbs.append(nest([
                (f"{part}{sfx}", [
                    hinge(f"{part}{sfx}_joint", (0, start), v[f"{part}_joint_lower"],
                          v[f"{part}_joint_upper"], axis="0 -1 0"),
                    capsule(f"{part}{sfx}_geom", (0, start), end, v[f"{part}_radius"], rgba),
                ])
                for part, start, end in segments
            ], depth=3))
        return document("walker2d", HEAD, torso, limbs), (height - DEFAULT_HEIGHT) / DEFAULT_HEIGHT
