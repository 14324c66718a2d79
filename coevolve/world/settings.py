"""World settings: physics and episode rules shared by every robot and every condition."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class WorldSettings:
    """The numbers of the released code's world (docs/fidelity.md, W1–W20), one field per rule."""

    gravity: float = -9.8
    timestep: float = 0.0165  # one control step; the solver splits it into `substeps`
    substeps: int = 4
    solver_iterations: int = 5
    contact_erp: float = 0.9
    plane_friction: float = 0.8
    plane_restitution: float = 0.5
    max_steps: int = 1000
    joint_perturbation: float = 0.1  # initial joint angles ~ U[-0.1, 0.1] rad
    target_x: float = 1000.0
    joint_speed_limit: float = 5.0  # compared with 0.1·q̇, i.e. 50 rad/s (docs/fidelity.md W9)
    body_speed_limit: float = 5.0  # m/s, chains' element speeds
    speed_penalty: float = 500.0  # coefficient of (Σ excess / 10)²
    null_torque: bool = True  # torques pushing a joint further into a reached limit are ignored
    scale_termination_height: bool = True  # a taller body must stay proportionally higher
    energy_from: str = "torque"  # chains: "torque" (applied, clipped) or "output" (raw net output)
    # how the steps run, not what they compute: "compiled" (Bullet's C API from compiled code,
    # where built) or "python" (the reference loop); both give the same bits
    loop: str = "compiled"

    def __post_init__(self) -> None:
        if self.energy_from not in ("torque", "output"):
            raise ValueError(
                f"world.energy_from is {self.energy_from!r}; allowed: torque, output"
            )
        if self.loop not in ("compiled", "python"):
            raise ValueError(f"world.loop is {self.loop!r}; allowed: compiled, python")
        if self.max_steps < 1:
            raise ValueError(f"world.max_steps is {self.max_steps}; it must be >= 1")
