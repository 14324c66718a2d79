"""Every random draw of a run comes from (run seed, purpose, indices): no streams to carry over.

A resumed run, or one spread over any number of workers, draws exactly the same numbers, because no
generator outlives the episode or generation that owns it.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Purpose(IntEnum):
    BRAIN_INIT = 1
    EPISODE = 2  # initial joint perturbation of an evolution episode
    ACTION_NOISE = 3
    NORMALISER = 4  # the ~1 % draw of which episodes feed the observation normaliser
    POST_EVAL = 5
    FINAL_TEST = 6


# candidate indices of a generation: 0..2B-1 the samples, then the centroid
CENTROID = -1


def seed_for(run_seed: int, purpose: Purpose, *indices: int) -> np.random.SeedSequence:
    """The seed of one draw; negative indices are mapped to non-negative entropy words."""
    words = [int(run_seed), int(purpose), *((i if i >= 0 else 2**32 + i) for i in indices)]
    return np.random.SeedSequence(words)


def chance(run_seed: int, purpose: Purpose, *indices: int) -> float:
    """One uniform draw in [0, 1)."""
    return float(np.random.default_rng(seed_for(run_seed, purpose, *indices)).random())
