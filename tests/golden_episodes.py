"""Golden episodes: single episodes of every robot at full length, as a worker runs them, recorded
at commit 08eadad (before issue 12's speed work).

Finer than the golden runs (tests/golden_runs.py): the chains run all 1000 steps, and one worker
runs a sequence in which the body repeats, changes and comes back (as in the fixed and
pre-evolved conditions and the post-evaluation), so a path that keeps or reuses anything between
episodes is caught. Each episode keeps its return, its length and a SHA-256 of its raw observation
sums (the normaliser's input: every observation of every step, to the last bit).

Record again only on purpose: `python tests/golden_episodes.py` (from the repository root).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from coevolve.evolution.evaluation import EpisodeTask, Evaluator, EvaluatorSpec
from coevolve.world import WorldSettings

GOLDEN = Path(__file__).resolve().parent / "golden" / "episodes.json"
ROBOTS = ("walker", "cheetah", "chain7", "chain13")
# which body each episode of the sequence has: 0 = hand-designed, 1 and 2 = two evolved ones
BODIES = (1, 1, 2, 1, 0, 0, 2, 2)
BRAINS = (0, 0, 1, 1, 0, 1, 1, 2)


def _tasks(evaluator: Evaluator) -> list[EpisodeTask]:
    """The sequence of one robot: fixed random brains and bodies, one seed per episode."""
    rng = np.random.default_rng(12)
    net, n_genes = evaluator.network, evaluator.sim.body.n_genes
    brains = [net.init_params(rng) * scale for scale in (1.0, 20.0, 50.0)]
    bodies = [np.zeros(n_genes), *rng.normal(0.0, 0.7, (2, n_genes))]
    mean = rng.normal(0.0, 0.1, net.n_in)
    std = rng.uniform(0.5, 1.5, net.n_in)
    return [EpisodeTask(brains[b], bodies[g], mean, std, np.random.SeedSequence([k, 5]),
                        np.random.SeedSequence([k, 6]), collect=True)
            for k, (g, b) in enumerate(zip(BODIES, BRAINS, strict=True))]


def evaluator(robot: str) -> Evaluator:
    return Evaluator(EvaluatorSpec(robot, "tanh", WorldSettings(), 50, 0.01))


def episodes(robot: str) -> list[dict[str, Any]]:
    """Run the robot's sequence in one evaluator, in order."""
    ev = evaluator(robot)
    try:
        out = []
        for task in _tasks(ev):
            o = ev(task)
            digest = hashlib.sha256(o.obs_sum.tobytes() + o.obs_sumsq.tobytes()).hexdigest()
            out.append({"ret": o.ret, "steps": o.steps, "obs_sha256": digest})
        return out
    finally:
        ev.close()


def load() -> dict[str, list[dict[str, Any]]]:
    return json.loads(GOLDEN.read_text())["episodes"]


if __name__ == "__main__":
    from coevolve import numerics

    numerics.ensure_pinned()  # the numbers the command line computes
    record = {"commit": "08eadad", "episodes": {robot: episodes(robot) for robot in ROBOTS}}
    GOLDEN.write_text(json.dumps(record, indent=1) + "\n")
    print(f"recorded {GOLDEN}")
