"""Every random draw of a run comes from (run stream, purpose, indices): no streams to carry over.

A resumed run, or one spread over any number of workers, draws exactly the same numbers, because no
generator outlives the episode or generation that owns it.

A run's stream is its seed salted with its condition (`seeding="independent"`, the default): runs
of different conditions with the same seed share no draw, so the conditions are the independent
samples the Mann-Whitney tests assume. `seeding="paired"` drops the salt, as the released code
did (seed s in every condition): same initial network and same episode perturbations.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum
from typing import Literal

import numpy as np

from coevolve.evolution import conditions

Seeding = Literal["independent", "paired"]
SEEDINGS: tuple[str, ...] = ("independent", "paired")


class Purpose(IntEnum):
    BRAIN_INIT = 1
    EPISODE = 2  # initial joint perturbation of an evolution episode
    ACTION_NOISE = 3
    NORMALISER = 4  # the ~1 % draw of which episodes feed the observation normaliser
    POST_EVAL = 5
    FINAL_TEST = 6


# candidate indices of a generation: 0..2B-1 the samples, then the centroid
CENTROID = -1


def run_stream(seed: int, condition: str, seeding: Seeding = "independent") -> tuple[int, ...]:
    """The entropy words every draw of a run starts with: (seed, condition salt) or (seed,)."""
    if seeding not in SEEDINGS:
        raise ValueError(f"seeding {seeding!r} is not allowed; allowed: {', '.join(SEEDINGS)}")
    if seeding == "paired":
        return (int(seed),)
    return (int(seed), conditions.condition(condition).salt)  # each condition's own, forever


Stream = int | Sequence[int]


def seed_for(stream: Stream, purpose: Purpose, *indices: int) -> np.random.SeedSequence:
    """The seed of one draw; negative indices are mapped to non-negative entropy words."""
    head = [int(stream)] if isinstance(stream, int) else [int(w) for w in stream]
    words = [*head, int(purpose), *((i if i >= 0 else 2**32 + i) for i in indices)]
    return np.random.SeedSequence(words)


def chance(stream: Stream, purpose: Purpose, *indices: int) -> float:
    """One uniform draw in [0, 1)."""
    return float(np.random.default_rng(seed_for(stream, purpose, *indices)).random())
