"""The Hopper as a coevolve robot: a one-legged Walker2D (pybullet_data's mjcf/hopper.xml) whose
14 body genes are its segments' lengths and radii and its joints' ranges, each ± change_rate of
the hand-designed value (the walker's rule). All-zero genes rebuild hopper.xml: the same
segments, joints and ranges. Registered through entry points only (pyproject.toml)."""

from __future__ import annotations

from coevolve.body import Body
from coevolve.body.genes import Gene, joint_range, relative
from coevolve.body.mjcf import capsule, document, hinge, nest, root_joints
from coevolve.robots import Robot
from coevolve.world import Task

ANKLE = 0.1  # height of the ankle (the foot's axis) above the floor, m
DEFAULT_HEIGHT = 1.35  # torso + thigh + leg of hopper.xml
HEAD = [  # hopper.xml's compiler, defaults and integrator
    '<compiler angle="degree" coordinate="global" inertiafromgeom="true"/>',
    "<default>",
    '  <joint armature="1" damping="1" limited="true"/>',
    '  <geom conaffinity="1" condim="1" contype="1" margin="0.001" friction="0.8 .1 .1" '
    'rgba="0.8 0.6 .4 1" solimp=".8 .8 .01" solref=".02 1"/>',
    "</default>",
    '<option integrator="RK4" timestep="0.002"/>',
]


class Hopper(Body):
    robot = "hopper"

    def __init__(self, squash: str = "tanh", change_rate: float = 0.2,
                 start_lift: float = 0.0) -> None:
        self.rate = change_rate
        self.start_lift = start_lift  # extra start height, m
        super().__init__(squash)

    def make_genes(self) -> tuple[Gene, ...]:
        r = self.rate
        return (
            relative("torso_length", 0.40, r),
            relative("thigh_length", 0.45, r),
            relative("leg_length", 0.50, r),
            relative("foot_length", 0.39, r),  # heel 1/3 behind the ankle, toe 2/3 ahead
            relative("torso_radius", 0.05, r),
            relative("thigh_radius", 0.05, r),
            relative("leg_radius", 0.04, r),
            relative("foot_radius", 0.06, r),
            *joint_range("thigh_joint", -150.0, 0.0, r, unit="deg"),
            *joint_range("leg_joint", -150.0, 0.0, r, unit="deg"),
            *joint_range("foot_joint", -45.0, 45.0, r, unit="deg"),
        )

    def build(self, v: dict[str, float]) -> tuple[str, float]:
        ankle = ANKLE + self.start_lift
        knee = ankle + v["leg_length"]
        hip = knee + v["thigh_length"]
        top = hip + v["torso_length"]
        heel, toe = -v["foot_length"] / 3.0, 2.0 * v["foot_length"] / 3.0
        torso = [*root_joints(' ref="1.25"'),
                 capsule("torso_geom", (0, top), (0, hip), v["torso_radius"])]
        segments = (("thigh", (0, hip), (0, knee)), ("leg", (0, knee), (0, ankle)),
                    ("foot", (heel, ankle), (toe, ankle)))
        leg = nest([
            (part, [hinge(f"{part}_joint", (0, start[1]), v[f"{part}_joint_lower"],
                          v[f"{part}_joint_upper"], axis="0 -1 0"),
                    capsule(f"{part}_geom", start, end, v[f"{part}_radius"])])
            for part, start, end in segments
        ], depth=3)
        height = v["torso_length"] + v["thigh_length"] + v["leg_length"]
        # the termination height follows the body's height, as the walker's does
        return document("hopper", HEAD, torso, [leg]), (height - DEFAULT_HEIGHT) / DEFAULT_HEIGHT


HOPPER = Robot(
    "hopper", Hopper,
    Task("hopper", power=0.75, motor_coefs=(200.0, 200.0, 200.0), contact_links=("foot",),
         min_height=0.8, max_pitch=1.0),
    label="Hopper", picture=(110, 190))
