"""What a robot is asked to do: motor strengths, sensed contacts, penalties, when it falls (each
robot's own are registered with it, coevolve.robots)."""

from __future__ import annotations

from dataclasses import dataclass

ENDINGS = ("height", "pitch", "contact")  # the termination rules a task may have, by name


@dataclass(frozen=True)
class Task:
    """Per-robot rules of the episode (docs/fidelity.md, World and episode)."""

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
    def endings(self) -> tuple[str, ...]:
        """The termination rules this task has, of ENDINGS (none: every episode runs to its
        step cap, as the chains' do)."""
        has = (self.min_height is not None, self.max_pitch is not None, bool(self.fall_links))
        return tuple(e for e, present in zip(ENDINGS, has, strict=True) if present)

    @property
    def n_actions(self) -> int:
        return len(self.motor_coefs)

    @property
    def n_obs(self) -> int:
        return 8 + 2 * self.n_actions + len(self.contact_links)
