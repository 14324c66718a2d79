"""The genome is one flat vector `[brain | body genes]`; the condition decides which part evolves.

Conditions differ only in this (DESIGN.md §3.1): `fixed` evolves the brain on the hand-designed
body, `coevolving` evolves both starting from the hand-designed body, `pre_evolved` evolves the
brain on a body frozen to the genes of a co-evolved individual.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CONDITIONS: tuple[str, ...] = ("fixed", "coevolving", "pre_evolved")


@dataclass(frozen=True)
class Genome:
    condition: str
    n_brain: int
    n_body: int
    frozen_body: np.ndarray = field(repr=False)  # the body of conditions whose body is not evolved

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(
                f"unknown condition {self.condition!r}; allowed: {', '.join(CONDITIONS)}")
        if self.frozen_body.shape != (self.n_body,):
            raise ValueError(f"frozen body has {self.frozen_body.shape} genes, expected "
                             f"({self.n_body},)")

    @classmethod
    def make(cls, condition: str, n_brain: int, n_body: int,
             source_body: np.ndarray | None = None) -> Genome:
        if condition == "pre_evolved":
            if source_body is None:
                raise ValueError("condition pre_evolved needs the body genes of a co-evolved run")
            body = np.array(source_body, dtype=float)
        else:
            body = np.zeros(n_body)
        return cls(condition, n_brain, n_body, body)

    @property
    def evolves_body(self) -> bool:
        return self.condition == "coevolving"

    @property
    def size(self) -> int:
        return self.n_brain + (self.n_body if self.evolves_body else 0)

    def initial(self, brain: np.ndarray) -> np.ndarray:
        """Generation 0: the given brain, and body genes at 0 (the hand-designed body)."""
        return np.concatenate([brain, np.zeros(self.n_body)]) if self.evolves_body else brain.copy()

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(brain parameters, body genes) of one genome."""
        if self.evolves_body:
            return x[: self.n_brain], x[self.n_brain:]
        return x, self.frozen_body
