"""What CPU-independent results cost: real walker episodes (network, action noise, physics) in a
process under the pinned numerics against one whose libraries pick kernels from this CPU.

Both children run the same episodes, alternating, one at a time; the figure is the median over
repeats of pinned / native episode steps per second (1.0: the pin is free).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys

from coevolve import numerics

CHILD = r"""
import json, sys, time
import numpy as np
from coevolve.brain import Network
from coevolve.evolution.evaluation import EpisodeTask, Evaluator, EvaluatorSpec
from coevolve.world import WorldSettings
ev = Evaluator(EvaluatorSpec("walker", "tanh", WorldSettings(), 50, 0.01))
net = ev.network
rng = np.random.default_rng(0)
brains = [net.init_params(rng) * 3 for _ in range(int(sys.argv[1]))]
mean, std = np.zeros(net.n_in), np.ones(net.n_in)
genes = np.zeros(ev.sim.body.n_genes)
ev(EpisodeTask(brains[0], genes, mean, std, np.random.SeedSequence(0), np.random.SeedSequence(1)))
steps, t0 = 0, time.perf_counter()
for i, b in enumerate(brains):
    o = ev(EpisodeTask(b, genes, mean, std, np.random.SeedSequence([i]),
                       np.random.SeedSequence([i, 1])))
    steps += o.steps
print(json.dumps({"steps_per_s": steps / (time.perf_counter() - t0), "steps": steps}))
"""


def _speed(env: dict[str, str], episodes: int) -> float:
    out = subprocess.run([sys.executable, "-c", CHILD, str(episodes)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])["steps_per_s"]


def run(quick: bool = False) -> dict[str, float]:
    repeats, episodes = (3, 20) if quick else (7, 60)
    pinned_env = numerics.pinned_environ(os.environ)
    native_env = numerics.native_environ(os.environ)
    pinned, native = [], []
    for _ in range(repeats):
        pinned.append(_speed(pinned_env, episodes))
        native.append(_speed(native_env, episodes))
    ratio = statistics.median(p / n for p, n in zip(pinned, native, strict=True))
    print(f"walker episodes: pinned {statistics.median(pinned):.0f} steps/s, native "
          f"{statistics.median(native):.0f} steps/s, ratio {ratio:.3f}")
    return {"numerics_pinned_steps_per_s_walker": round(statistics.median(pinned), 1),
            "numerics_native_steps_per_s_walker": round(statistics.median(native), 1),
            "numerics_pin_speed_ratio": round(ratio, 4)}
