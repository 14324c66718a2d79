"""Speed of real runs against the bare PyBullet loop, and what every episode costs besides steps.

A run early in evolution (and all of a reduced-scale study) has episodes of ~20–100 steps, so what
each episode pays once (a fresh world, the ground, the body's MJCF, finding its joints, the joint
perturbation, the policy's set-up, the messages to and from a worker) weighs as much as the
physics. Figures (medians over 3 walker and, with ``--long``, 2 chain7 repeats; chain7's
1000-step episodes make its figures most of the 18 minutes the full section took, so the
day-to-day `make bench` has the walker's only):

* ``run_efficiency_<robot>_<condition>``: env steps/s of a real run (`Evolution` writing a run
  directory, 1 worker, seed 0, generations after the first two and before the last, i.e. at a
  steady generation rate) ÷ the bare-loop steps/s of the same robot (world_bench's bare loop:
  torque call and `stepSimulation` only), run for 300 steps after each generation, so that a
  slow phase of the shared machine falls on both alike. ``run_efficiency_<robot>`` is the lower
  condition. Each run is made with the compiled loop (the default; these names) and, with
  ``--long``, with the Python loop too (``…_python``: what every run did before issue 18),
  alternately.
  Seconds are CPU seconds of this process (a 1-worker run is one single-threaded process), so
  colleagues' jobs on the shared cores do not count; on a quiet machine they are wall seconds.
  Walker runs as a researcher runs it (20 pairs); chain7 with 5 pairs (its 1000-step episodes make
  a 20-pair generation take ~15 s, and the pairs change no per-step or per-episode cost).
* ``physics_cost_ratio_<robot>_<condition>``: CPU seconds per step of the physics of real
  episodes (each episode's own torques replayed in the bare loop from its start) ÷ those of the
  bare loop of random torques, alternately. A run spends at least that on physics, so its
  efficiency cannot pass 1 / this ratio, whatever the rest costs.
* ``episode_overhead_ms_<part>_<robot>_<condition>`` and ``episode_overhead_share_<part>_…``: the
  per-episode cost of each part of the start of an episode, timed inside real episodes as a
  worker runs them (the Simulator's build steps and the policy set-up, wrapped with a clock), and
  ``transfer``: pickling and unpickling the episode's task and outcome, which every episode pays
  with 2 or more workers. Shares are of the sum of the parts.
"""

from __future__ import annotations

import pickle
import statistics
from collections.abc import Callable
from typing import Any

import numpy as np

from bench.evolution_bench import evolve, settings_for
from bench.world_bench import CLOCK, bare_seconds, loop_seconds
from coevolve.evolution import evaluation
from coevolve.evolution.engine import Evolution, EvolutionSettings, evaluator_spec
from coevolve.evolution.evaluation import EpisodeTask, Evaluator
from coevolve.evolution.genome import Genome
from coevolve.robots import simulator
from coevolve.world.compiled import LOOPS
from coevolve.world.episode import motor_torques

ROBOTS = ("walker", "chain7")
LONG_ONLY = ("chain7",)  # robots measured with --long only (minutes of 1000-step episodes)
CONDITIONS = ("fixed", "coevolving")
# (budget, extra overrides) of the timed run; budgets give ~12 walker and 4 chain7 generations
RUNS: dict[str, tuple[int, tuple[str, ...]]] = {
    "walker": (20_000, ()),
    "chain7": (42_001, ("es.pairs=5",)),
}
QUICK_RUNS: dict[str, tuple[int, tuple[str, ...]]] = {
    "walker": (10_000, ()),
    "chain7": (24_001, ("es.pairs=2",)),
}
REPEATS = {"walker": 3, "chain7": 2}  # of each run (chain7's take 15 s each)
WARMUP = 2  # generations left out at the start (the first also runs its own candidates)
BARE_SLICE = 300  # bare-loop steps after each generation
# the parts of an episode's start, as the Simulator's build steps and the evaluator name them
SIM_PARTS = ("reset_world", "add_plane", "remove_body", "restart", "load", "scan", "perturb")
PARTS = ("reset_world", "add_plane", "remove_body", "restart", "plan", "load", "scan", "perturb",
         "policy", "transfer")


def _settings(robot: str, condition: str, quick: bool = False,
              loop: str = "compiled") -> EvolutionSettings:
    steps, extra = (QUICK_RUNS if quick else RUNS)[robot]
    return settings_for(robot, condition, 1, steps, ("seed=0", f"world.loop={loop}", *extra),
                        final_episodes=1)


def efficiency(settings: EvolutionSettings) -> tuple[float, float]:
    """(env steps per CPU second of a run over its steady generations, those of the bare loop)
    with a slice of the bare loop (BARE_SLICE steps) after every generation, so that both see
    the same phases of the machine. Steady: not the first WARMUP generations, not the last."""
    seconds: list[float] = []
    bare: list[tuple[int, float]] = []
    sim = simulator(settings.robot, camera=False)  # the default loop: only its bare loop runs
    rng = np.random.default_rng(0)

    def interleave(evo: Evolution) -> None:
        inner = evo._generation

        def timed(*args: Any) -> Any:
            t0 = CLOCK()
            out = inner(*args)
            seconds.append(CLOCK() - t0)
            steps, t = loop_seconds({sim.loop: sim}, BARE_SLICE, rng, len(seconds))
            bare.append((steps, t["bare"]))
            return out

        evo._generation = timed  # type: ignore[method-assign]

    try:
        _, rows, _ = evolve(settings, interleave)
    finally:
        sim.close()
    steps = np.diff([0, *(int(r["steps"]) for r in rows)])
    keep = slice(WARMUP, len(rows) - 1)
    if len(steps[keep]) < 1:
        raise RuntimeError(f"{settings.robot}: only {len(rows)} generations; raise the budget")
    bare_steps, bare_seconds = (sum(x) for x in zip(*bare[keep], strict=True))
    return float(steps[keep].sum() / sum(seconds[keep])), bare_steps / bare_seconds


# ------------------------------------------------------------------------------ episode parts
class _Clock:
    """Seconds spent in named callables, wrapped in place (instance or module attributes)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def wrap(self, owner: Any, name: str, part: str | None = None) -> None:
        inner: Callable[..., Any] = getattr(owner, name)
        key = part or name
        self.seconds.setdefault(key, 0.0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = CLOCK()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds[key] += CLOCK() - t0

        setattr(owner, name, timed)


def _tasks(settings: EvolutionSettings, evaluator: Evaluator, n: int) -> list[EpisodeTask]:
    """Episode tasks like a generation's: brains near the initial one, the condition's bodies."""
    net, body = evaluator.network, evaluator.sim.body
    genome = Genome.make(settings.condition_rules, net.n_params, body.n_genes, None)
    rng = np.random.default_rng(3)
    x0 = genome.initial(net.init_params(rng))
    mean, std = np.zeros(net.n_in), np.ones(net.n_in)
    tasks = []
    for k in range(n):
        brain, genes = genome.split(x0 + 0.02 * rng.standard_normal(x0.size))
        tasks.append(EpisodeTask(brain, genes, mean, std, np.random.SeedSequence([k, 1]),
                                 np.random.SeedSequence([k, 2])))
    return tasks


def episode_parts(robot: str, condition: str, episodes: int) -> dict[str, float]:
    """Mean ms per episode of each part, over `episodes` real episodes run in order."""
    s = _settings(robot, condition)
    evaluator = Evaluator(evaluator_spec(s))
    clock = _Clock()
    for name in SIM_PARTS:
        if hasattr(evaluator.sim, name):  # (older code, in before/after comparisons)
            clock.wrap(evaluator.sim, name)
        else:
            clock.seconds[name] = 0.0
    clock.wrap(evaluator.sim.body, "plan")
    policy_class = evaluation.Policy
    clock.wrap(evaluation, "Policy", "policy")
    clock.seconds["transfer"] = 0.0
    try:
        for task in _tasks(s, evaluator, episodes):
            outcome = evaluator(task)
            t0 = CLOCK()
            pickle.loads(pickle.dumps(task))
            pickle.loads(pickle.dumps(outcome))
            clock.seconds["transfer"] += CLOCK() - t0
    finally:
        evaluation.Policy = policy_class  # type: ignore[misc]
        evaluator.close()
    return {part: clock.seconds[part] / episodes * 1e3 for part in PARTS}


def _applied_torques(evaluator: Evaluator, task: EpisodeTask) -> list[list[float]]:
    """Run `task` as a worker does; the torques its episode applied, step by step."""
    sim = evaluator.sim
    scale, null_torque, n = sim.torque_scale.tolist(), sim.settings.null_torque, sim.n_actions
    inner, torques = sim.episode, []

    def recording(genes: Any, controller: Any, seed: Any, **kw: Any) -> Any:
        def control(obs: np.ndarray) -> np.ndarray:
            action = controller(obs)  # what the loop makes of it (episode.motor_torques)
            torques.append(motor_torques(action.tolist(), scale, obs[8:8 + 2 * n:2].tolist(),
                                         null_torque))
            return action
        return inner(genes, control, seed, **kw)

    sim.episode = recording  # type: ignore[method-assign]
    try:
        evaluator(task)
    finally:
        sim.episode = inner  # type: ignore[method-assign]
    return torques


def physics_cost_ratio(robot: str, condition: str, episodes: int) -> float:
    """Physics CPU s per step of real episodes (their torques replayed in the bare loop) ÷
    that of the bare loop of random torques, over `episodes` episodes and as many random
    steps, alternately."""
    s = _settings(robot, condition)
    evaluator = Evaluator(evaluator_spec(s))
    rng = np.random.default_rng(5)
    real = random = 0.0
    real_steps = random_steps = 0
    try:
        for k, task in enumerate(_tasks(s, evaluator, episodes)):
            torques = _applied_torques(evaluator, task)
            real += bare_seconds(evaluator.sim, torques, task.episode_seed, task.body)
            real_steps += len(torques)
            done, seconds = loop_seconds({"episodes": evaluator.sim}, len(torques), rng, k)
            random += seconds["bare"]
            random_steps += done
    finally:
        evaluator.close()
    return (real / real_steps) / (random / random_steps)


# ------------------------------------------------------------------------------------- run
def run(quick: bool = False, long: bool = False) -> dict[str, float]:
    """Real-run efficiency of the walker (and, with `long`, chain7), fixed and co-evolving, on
    both loops, and the per-episode split."""
    robots = [r for r in ROBOTS if long or r not in LONG_ONLY]
    loops = LOOPS if long else ("compiled",)  # the Python loop's runs: issue 18's before
    ratios: dict[tuple[str, str, str], list[float]] = {}
    rates: dict[tuple[str, str, str], list[float]] = {}
    bares: dict[str, list[float]] = {}
    for rep in range(max(REPEATS.values())):
        for robot in robots:
            if rep >= (1 if quick else REPEATS[robot]):
                continue
            for condition in CONDITIONS:
                for loop in loops:
                    rate, bare = efficiency(_settings(robot, condition, quick, loop))
                    key = (robot, condition, loop)
                    bares.setdefault(robot, []).append(bare)
                    rates.setdefault(key, []).append(rate)
                    ratios.setdefault(key, []).append(rate / bare)
    figures: dict[str, float] = {}
    print("real runs, 1 worker, medians of " + ", ".join(
        f"{1 if quick else REPEATS[robot]} ({robot})" for robot in robots)
        + " repeats: env steps/s ÷ bare-loop steps/s")
    for robot in robots:
        figures[f"run_bare_steps_per_s_{robot}"] = round(statistics.median(bares[robot]), 1)
        for loop in loops:
            tail = "" if loop == "compiled" else f"_{loop}"
            for condition in CONDITIONS:
                key = (robot, condition, loop)
                rate, ratio = statistics.median(rates[key]), statistics.median(ratios[key])
                figures[f"run_steps_per_s_{robot}_{condition}{tail}"] = round(rate, 1)
                figures[f"run_efficiency_{robot}_{condition}{tail}"] = round(ratio, 4)
                print(f"  {robot:7} {condition:11} {loop:8} {rate:7.0f} steps/s  bare "
                      f"{statistics.median(bares[robot]):7.0f}  efficiency {ratio:.3f}  "
                      f"({', '.join(f'{x:.3f}' for x in ratios[key])})")
            figures[f"run_efficiency_{robot}{tail}"] = min(
                figures[f"run_efficiency_{robot}_{c}{tail}"] for c in CONDITIONS)
    print("physics of real episodes (their torques, bare loop) ÷ of random torques, per step: "
          "a run's efficiency is at most 1 / this")
    for robot in robots:
        for condition in CONDITIONS:
            ratio = physics_cost_ratio(robot, condition, 6 if quick or robot != "walker"
                                       else 200)
            figures[f"physics_cost_ratio_{robot}_{condition}"] = round(ratio, 4)
            print(f"  {robot:7} {condition:11} {ratio:.3f}  (efficiency at most {1 / ratio:.3f})")
    print("per-episode overhead, ms (share of the parts' sum); transfer is paid with >= 2 "
          "workers")
    for robot in robots:
        for condition in CONDITIONS:
            ms = episode_parts(robot, condition, 20 if quick or robot != "walker" else 300)
            total = sum(ms.values())
            figures[f"episode_overhead_ms_{robot}_{condition}"] = round(total, 4)
            for part, v in ms.items():
                figures[f"episode_overhead_ms_{part}_{robot}_{condition}"] = round(v, 4)
                figures[f"episode_overhead_share_{part}_{robot}_{condition}"] = round(
                    v / total, 4)
            print(f"  {robot:7} {condition:11} {total:6.3f} ms: " + ", ".join(
                f"{part} {v:.3f} ({v / total:.0%})" for part, v in ms.items()))
    return figures


if __name__ == "__main__":
    run()
