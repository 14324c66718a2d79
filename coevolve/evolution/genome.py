"""The genome is one flat vector `[brain | body genes]`; the condition decides which part evolves.

Conditions differ only in this (docs/evolution.md): `fixed` evolves the brain on the hand-designed
body, `coevolving` evolves both starting from the hand-designed body, `pre_evolved` evolves the
brain on a body frozen to the genes of a co-evolved individual (coevolve.evolution.conditions).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coevolve.evolution.conditions import Condition


@dataclass(frozen=True)
class Genome:
    condition: Condition
    n_brain: int
    n_body: int
    frozen_body: np.ndarray = field(repr=False)  # the body of conditions whose body is not evolved

    def __post_init__(self) -> None:
        if self.frozen_body.shape != (self.n_body,):
            raise ValueError(f"frozen body has {self.frozen_body.shape} genes, expected "
                             f"({self.n_body},)")

    @classmethod
    def make(cls, condition: Condition, n_brain: int, n_body: int,
             source_body: np.ndarray | None = None) -> Genome:
        return cls(condition, n_brain, n_body, condition.initial_body(n_body, source_body))

    @property
    def evolves_body(self) -> bool:
        return self.condition.evolves_body

    @property
    def size(self) -> int:
        return self.n_brain + (self.n_body if self.evolves_body else 0)

    def initial(self, brain: np.ndarray) -> np.ndarray:
        """Generation 0: the given brain, and the condition's initial body genes when they
        evolve (the hand-designed body)."""
        if self.evolves_body:
            return np.concatenate([brain, self.frozen_body])
        return brain.copy()

    def mask(self, steps: int) -> np.ndarray | None:
        """Which genes of the optimiser's vector evolve after `steps` steps (None: all)."""
        mask = self.condition.mask(steps, self.n_brain, self.n_body)
        if mask is not None and np.shape(mask) != (self.size,):
            raise ValueError(f"condition {self.condition.name}: its mask has shape "
                             f"{np.shape(mask)}; the optimiser's vector has {self.size} genes")
        return None if mask is None else np.asarray(mask, dtype=bool)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(brain parameters, body genes) of one genome."""
        if self.evolves_body:
            return x[: self.n_brain], x[self.n_brain:]
        return x, self.frozen_body
