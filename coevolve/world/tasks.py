"""What each robot is asked to do: motor strengths, sensed contacts, penalties, when it falls."""

from __future__ import annotations

from dataclasses import dataclass

from coevolve.body.chain import segment_names


@dataclass(frozen=True)
class Task:
    """Per-robot rules of the episode (reference simulation.md §2–§5)."""

    robot: str
    power: float
    motor_coefs: tuple[float, ...]  # per active joint, pybullet joint order
    contact_links: tuple[str, ...]  # links whose floor contact is observed (obs tail)
    fall_links: tuple[str, ...] = ()  # a floor contact of any of these ends the episode
    min_height: float | None = None  # torso COM height below which the episode ends
    max_pitch: float | None = None  # |pitch| above which the episode ends
    limit_penalty: float = 0.0  # per joint at a limit, per step
    floor_penalty: float = 0.0  # per element touching the floor, per step
    energy_coef: float = 0.0  # per N·m of summed absolute torque, per step
    body_speed_penalty: bool = False  # penalise element speeds above the limit (chains)

    @property
    def n_actions(self) -> int:
        return len(self.motor_coefs)

    @property
    def n_obs(self) -> int:
        return 8 + 2 * self.n_actions + len(self.contact_links)


def _chain(robot: str, side_segments: int, energy: float) -> Task:
    elements = ("torso", *segment_names(side_segments))
    return Task(robot, power=0.9, motor_coefs=(100.0,) * (2 * side_segments),
                contact_links=elements, floor_penalty=0.1, energy_coef=energy,
                body_speed_penalty=True)


TASKS: dict[str, Task] = {
    # both feet at 30: the released code's 100 for the left foot is a string-compare bug
    "walker": Task("walker", power=0.4, motor_coefs=(100.0, 100.0, 30.0, 100.0, 100.0, 30.0),
                   contact_links=("foot", "foot_left"), min_height=0.8, max_pitch=1.0),
    # the paper ends the episode when head, torso, thighs or shins touch the ground; head and
    # torso are one link
    "cheetah": Task("cheetah", power=0.9, motor_coefs=(120.0, 90.0, 60.0, 140.0, 60.0, 30.0),
                    contact_links=("ffoot", "fshin", "fthigh", "bfoot", "bshin", "bthigh"),
                    fall_links=("torso", "bthigh", "bshin", "fthigh", "fshin"),
                    min_height=0.3, max_pitch=1.0, limit_penalty=0.1),
    "chain7": _chain("chain7", 3, 0.001),
    "chain13": _chain("chain13", 6, 0.002),
}
