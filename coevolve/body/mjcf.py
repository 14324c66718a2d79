"""Small MJCF writers shared by the bodies (global coordinates, x-z plane, capsules and hinges)."""

from __future__ import annotations

Point = tuple[float, float]  # (x, z); every body lies in the x-z plane


def fmt(*xs: float) -> str:
    """Numbers as the released generator writes them (6 decimals, no '-0.000000').

    One %-format of all of them and one replace: a number written with 6 decimals contains
    '-0.000000' only when it is that whole number, so this is the per-number rule, 3x faster.
    """
    return (" ".join(["%.6f"] * len(xs)) % xs).replace("-0.000000", "0.000000")


def xyz(p: Point) -> str:
    return fmt(p[0], 0.0, p[1])


def capsule(name: str, a: Point, b: Point, radius: float, extra: str = "") -> str:
    return (f'<geom fromto="{xyz(a)} {xyz(b)}" name="{name}"{extra} size="{fmt(radius)}" '
            'type="capsule"/>')


def hinge(name: str, pos: Point, lo: float, hi: float, axis: str = "0 1 0", extra: str = "") -> str:
    return (f'<joint axis="{axis}"{extra} name="{name}" pos="{xyz(pos)}" range="{fmt(lo, hi)}" '
            'type="hinge"/>')


def root_joints(ignorez_extra: str = "") -> list[str]:
    """The planar root: slide x, slide z, hinge about y (named ignore* as in pybullet_envs)."""
    free = 'armature="0" {axis} damping="0" limited="false" name="{name}" pos="0 0 0"{extra} ' \
        'stiffness="0" type="{kind}"/>'
    specs = (("ignorex", "1 0 0", "slide", ""), ("ignorez", "0 0 1", "slide", ignorez_extra),
             ("ignorey", "0 1 0", "hinge", ""))
    return ["<joint " + free.format(axis=f'axis="{axis}"', name=name, extra=extra, kind=kind)
            for name, axis, kind, extra in specs]


def nest(bodies: list[tuple[str, list[str]]], depth: int) -> list[str]:
    """Nested <body> elements, each holding its lines, the next body inside the previous one."""
    lines: list[str] = []
    for i, (name, content) in enumerate(bodies):
        pad = "  " * (depth + i)
        lines.append(f'{pad}<body name="{name}">')
        lines.extend(f"{pad}  {line}" for line in content)
    lines.extend(f'{"  " * (depth + i)}</body>' for i in reversed(range(len(bodies))))
    return lines


def document(model: str, head: list[str], torso: list[str], limbs: list[list[str]]) -> str:
    """A whole MJCF file: compiler/default lines, then the torso body with its limbs."""
    lines = [f'<mujoco model="{model}">', *(f"  {h}" for h in head), "  <worldbody>",
             '    <body name="torso">', *(f"      {t}" for t in torso)]
    for limb in limbs:
        lines.extend(limb)
    lines += ["    </body>", "  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


# The defaults block the released code writes for the regenerated cheetah and the chains.
LOCOMOTOR_HEAD = [
    '<compiler angle="radian" coordinate="global" inertiafromgeom="true" settotalmass="14"/>',
    "<default>",
    '  <joint armature=".1" damping=".01" limited="true" solimplimit="0 .8 .03" '
    'solreflimit=".02 1" stiffness="8"/>',
    '  <geom conaffinity="0" condim="3" contype="1" friction="0.8 .1 .1" rgba="0.8 0.6 .4 1" '
    'solimp="0.0 0.8 0.01" solref="0.02 1"/>',
    '  <motor ctrllimited="true" ctrlrange="-1 1"/>',
    "</default>",
    '<size nstack="300000" nuser_geom="1"/>',
    '<option gravity="0 0 -9.81" timestep="0.01"/>',
]
