"""Speed of the optimisers and of the controller's per-step work (no physics involved).

``run()`` returns medians in milliseconds (one generation: ``ask()`` + ``tell()``, of OpenAI-ES as
``es_ask_tell_ms_<P>`` and of every other registered optimiser at its defaults as
``<name>_ask_tell_ms_<P>``) and
microseconds (one policy step: normalise, clip, net, noise). A run does ~2,300 generations and
~1e8 policy steps, so these show what the ES and the brain cost next to ``stepSimulation``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from coevolve.brain import Network, Policy
from coevolve.evolution import optimisers

ES_SIZES = {1470: "walker co-evolving", 2974: "chain13 co-evolving"}


def _es_generation_ms(n_params: int, repeats: int, name: str = optimisers.DEFAULT) -> float:
    chosen = optimisers.optimiser(name)
    es = chosen.start(np.zeros(n_params), chosen.configured(), seed=1)
    fitness = np.random.default_rng(0).standard_normal((repeats + 1, es.population))
    times = []
    for i in range(repeats + 1):  # the first generation warms caches up and is dropped
        start = time.perf_counter()
        es.ask()
        es.tell(fitness[i])
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:]) * 1e3


def _policy_us(n_in: int, n_out: int, steps: int, repeats: int) -> tuple[float, float]:
    """(median µs per step, median µs to build the per-episode Policy)."""
    net = Network(n_in, n_out)
    params = net.init_params(np.random.default_rng(0))
    mean, std = np.zeros(n_in), np.ones(n_in)
    obs = np.random.default_rng(1).standard_normal((steps, n_in)).astype(np.float32)
    step_times, init_times = [], []
    for r in range(repeats):
        start = time.perf_counter()
        policy = Policy(net, params, mean, std, noise_seed=(r, 7), max_steps=steps)
        init_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        for o in obs:
            policy(o)
        step_times.append((time.perf_counter() - start) / steps)
    return statistics.median(step_times) * 1e6, statistics.median(init_times) * 1e6


def run(quick: bool = False) -> dict[str, float]:
    """Time the ES generation for both genome sizes and the Walker2D policy step."""
    repeats = 5 if quick else 25
    results = {f"es_ask_tell_ms_{p}": _es_generation_ms(p, repeats) for p in ES_SIZES}
    others = [n for n in optimisers.names() if n != optimisers.DEFAULT]
    results |= {f"{n}_ask_tell_ms_{p}": _es_generation_ms(p, repeats, n) for n in others
                for p in ES_SIZES}
    step_us, init_us = _policy_us(22, 6, steps=1000, repeats=repeats if quick else 50)
    results["policy_step_us_walker"] = step_us
    results["policy_init_us_walker"] = init_us
    es_part = ", ".join(
        f"P={p} ({what}) {results[f'es_ask_tell_ms_{p}']:.2f} ms" for p, what in ES_SIZES.items()
    ) + "".join(f" | {n}: " + ", ".join(f"P={p} {results[f'{n}_ask_tell_ms_{p}']:.2f} ms"
                                        for p in ES_SIZES) for n in others)
    print(
        f"es ask+tell per generation: {es_part} | policy 22-50-6: "
        f"{step_us:.2f} µs/step, {init_us:.0f} µs/episode to build"
    )
    return results


if __name__ == "__main__":
    run()
