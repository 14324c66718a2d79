"""Speed of whole generations: worker scaling, the ES's own share, and the engine's overhead.

Generations of full-length episodes (1000 steps each) come from `chain7`: a chain never falls, so
every one of its 14 episodes a generation (2·5 candidates, the centroid, 3 post-evaluations) runs
to the step limit and a generation is always 14,000 steps (5 pairs, not the 20 of a real run: the
per-episode costs are the same, the packing bound is 2.0 either way, and the section takes a third
of the time, which keeps `make bench` within 10 minutes). Walker and cheetah episodes end early
under a random brain, which would make generations short and uneven.

Figures (medians over generations; each run is a real `Evolution` writing a real run directory).
The 1- and 2-worker generations alternate, the same generation for both, so that the load other
processes put on the shared cores falls on both alike:

* ``workers2_speedup``: env steps/s of a generation with 2 workers ÷ with 1 worker.
* ``es_overhead_fraction``: the ES's own work (normaliser statistics, ask, tell, normaliser
  update: ``Timings.es``) ÷ the generation's wall time, 2 workers, full-length episodes.
* ``generation_overhead_ratio``: generation wall time ÷ (its episodes' simulation time ÷ workers),
  2 workers: 1.0 would be perfect packing with no engine or IPC cost.
* ``workers2_packing_bound``: the best speedup the generation's structure allows on 2 workers:
  a steady generation's post-evaluation runs in one batch with the next generation's candidates
  (3 + 2·5 + 1 = 14 episodes), so 2 workers need ceil(14/2) = 7 rounds: 14/7 = 2.0.
* ``episode_slowdown_2workers``: seconds of simulation per episode (as the workers time them)
  with 2 workers ÷ with 1: what a second busy core costs each episode on this (shared) machine.
  ``workers2_speedup`` = 2 / (``generation_overhead_ratio`` × this), up to the ES's share.
* ``walker_1e6_steps_per_s_2workers``: a walker co-evolving run to 1e6 steps on 2 workers, and
  ``walker_1e6_steps_per_s_2workers_python`` the same run on the Python loop (what it was before
  issue 18): minutes each, so only with ``--long``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from coevolve.config import CONFIG_DIR
from coevolve.evolution.engine import Evolution, EvolutionSettings, Timings
from coevolve.records import RunRecorder

FULL_ROBOT = "chain7"


def settings_for(robot: str, condition: str, workers: int, budget: int, extra: tuple[str, ...] = (),
              **over) -> EvolutionSettings:
    """The settings `python -m coevolve robot=<robot> condition=<condition> <extra>` would run
    (no checkpoints before the end; `over` replaces fields)."""
    from hydra import compose, initialize_config_dir

    from coevolve.config import plain, register, settings_from

    register()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            f"robot={robot}", f"condition={condition}", f"budget.steps={budget}",
            f"evaluation.workers={workers}", *extra])
    s = settings_from(plain(cfg))
    return dataclasses.replace(s, checkpoint_seconds=math.inf, **over)


def evolve(settings: EvolutionSettings, hook: Callable[[Evolution], None] | None = None,
           ) -> tuple[Timings, list[dict[str, str]], float]:
    """Run to the budget in a throw-away directory: (timings, generations.csv rows, wall s);
    `hook` sees the run before it starts (e.g. to wrap its methods with a clock)."""
    import csv

    with tempfile.TemporaryDirectory(prefix="evolution-bench-") as d:
        run_dir = Path(d)
        recorder = RunRecorder(run_dir, settings.robot, settings.squash,
                               dict(settings.body_options))
        evo = Evolution(settings, run_dir, recorder)
        if hook is not None:
            hook(evo)
        start = time.perf_counter()
        evo.run()
        wall = time.perf_counter() - start
        with open(run_dir / "generations.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    return evo.timings, rows, wall


def _full_length(workers: int, generations: int, pairs: int, seed: int = 0,
                 ) -> dict[str, list[float]]:
    """Per-generation figures of `generations` chain7 generations of full-length episodes."""
    extra = (f"es.pairs={pairs}", f"seed={seed}")
    per_gen = settings_for(FULL_ROBOT, "coevolving", workers, 1, extra).episodes_per_generation
    per_gen *= 1000
    s = settings_for(FULL_ROBOT, "coevolving", workers, (generations - 1) * per_gen + 1, extra,
                     final_episodes=1)
    t, rows, _ = evolve(s)
    assert len(t.generations) == generations, (len(t.generations), generations)
    lengths = {float(r["episode_steps_mean"]) for r in rows}
    assert lengths == {1000.0}, f"{FULL_ROBOT} episodes were not full length: {lengths}"
    return {
        "steps_per_s": [per_gen / w for w in t.generations],
        "es_fraction": [e / w for e, w in zip(t.es, t.generations, strict=True)],
        "overhead": [w / (ep / workers) for w, ep in zip(t.generations, t.episode_seconds,
                                                         strict=True)],
        "wall": list(t.generations),
        "episode": list(t.episode_seconds),
    }


def _alternating(repeats: int, pairs: int) -> tuple[dict[int, dict[str, list[float]]],
                                                    list[float]]:
    """The same generation (seed i's second of three) with 1 worker, then with 2, `repeats`
    times: the two settings see the same work and, interleaved, about the same load from other
    processes. The second generation is the steady state: its post-evaluation runs in one batch
    with the third generation's candidates (the first also runs its own candidates, the last
    only its post-evaluation). Returns the per-setting figures and the per-repeat speedups."""
    runs: dict[int, dict[str, list[float]]] = {1: {}, 2: {}}
    speedups = []
    for i in range(repeats):
        for w in (1, 2):
            for k, v in _full_length(w, 3, pairs, seed=i).items():
                runs[w].setdefault(k, []).append(v[1])
        speedups.append(runs[2]["steps_per_s"][-1] / runs[1]["steps_per_s"][-1])
    return runs, speedups


def _walker_1e6(loop: str, workers: int = 2, steps: int = 1_000_000) -> dict[str, float]:
    s = settings_for("walker", "coevolving", workers, steps, (f"world.loop={loop}",),
                     final_episodes=10)
    t, rows, wall = evolve(s)
    done = int(rows[-1]["steps"])
    gen_wall = sum(t.generations)
    return {
        "steps_per_s": done / wall,  # the whole run: pool start, generations, final re-test
        "steps_per_s_generations": done / gen_wall,
        "generations": len(rows),
        "wall": wall,
        "es_fraction": statistics.median(e / w for e, w in zip(t.es, t.generations,
                                                                strict=True)),
        "overhead": statistics.median(w / (ep / workers) for w, ep in
                                      zip(t.generations, t.episode_seconds, strict=True)),
        "episode_steps_mean": done / sum(int(r["episodes"]) for r in rows),
    }


def _med(xs: list[float]) -> float:
    return statistics.median(xs)


def run(quick: bool = False, long: bool = False) -> dict[str, float]:
    """Time generations with 1 and 2 workers (and, with `long`, walker runs to 1e6 steps)."""
    load_before = os.getloadavg()[0]
    gens = 1 if quick else 2  # repeats of the alternating pair of generations
    pairs = 5  # 14 episodes a generation
    runs, speedups = _alternating(gens, pairs)
    one, two = runs[1], runs[2]
    episodes = settings_for(FULL_ROBOT, "coevolving", 2, 1,
                            (f"es.pairs={pairs}",)).episodes_per_generation
    rounds = (episodes + 1) // 2  # one batch (this post-evaluation + the next candidates)
    # seconds of simulation per episode, as the workers measured them
    per_episode = {w: _med([ep / episodes for ep in d["episode"]]) for w, d in ((1, one), (2, two))}
    results: dict[str, float] = {
        "workers2_speedup": _med(speedups),
        "workers2_speedup_min": min(speedups),
        "workers2_speedup_max": max(speedups),
        "es_overhead_fraction": _med(two["es_fraction"]),
        "es_overhead_fraction_1worker": _med(one["es_fraction"]),
        "generation_overhead_ratio": _med(two["overhead"]),
        "generation_overhead_ratio_1worker": _med(one["overhead"]),
        "generation_steps_per_s_1worker": _med(one["steps_per_s"]),
        "generation_steps_per_s_2workers": _med(two["steps_per_s"]),
        "generations_per_setting": float(gens),
        "load_average_1min_before": load_before,
        "workers2_packing_bound": episodes / rounds,
        "episode_slowdown_2workers": per_episode[2] / per_episode[1],
    }
    print(f"load average before: {load_before:.2f} (other processes on the shared cores skew "
          "every 2-worker figure)")
    print(f"{FULL_ROBOT} co-evolving, {episodes} full-length episodes (1000 steps) a generation; "
          f"the steady-state generation of {gens} runs with 1 and 2 workers, alternately; medians")
    print(f"  {'workers':>7}  {'gen wall s':>10}  {'steps/s':>8}  {'ES share':>8}  "
          f"{'wall/(sim/workers)':>18}")
    for w, d in ((1, one), (2, two)):
        print(f"  {w:>7}  {_med(d['wall']):>10.2f}  {_med(d['steps_per_s']):>8.0f}  "
              f"{_med(d['es_fraction']):>8.2%}  {_med(d['overhead']):>18.3f}")
    print(f"  workers2_speedup           {results['workers2_speedup']:.3f}  (target >= 1.9; "
          f"{gens} pairs: {', '.join(f'{x:.3f}' for x in speedups)})")
    print(f"    = 2 / (wall/(sim/workers) {results['generation_overhead_ratio']:.3f} x episode "
          f"slowdown {results['episode_slowdown_2workers']:.3f}, the same episode simulated "
          "while the other core simulates too)")
    print(f"    one batch of {episodes} episodes a generation (its post-evaluation with the next "
          f"generation's candidates), on 2 workers: at most {episodes}/{rounds} = "
          f"{episodes / rounds:.3f}")
    print(f"  es_overhead_fraction       {results['es_overhead_fraction']:.4f}  (target < 0.02)")
    print(f"  generation_overhead_ratio  {results['generation_overhead_ratio']:.3f}  "
          "(target <= 1.1)")
    if quick or not long:
        print("  walker to 1e6 steps: skipped (" + ("--quick" if quick else "without --long") + ")")
        return results
    for loop in ("python", "compiled"):
        w = _walker_1e6(loop)
        tail = "" if loop == "compiled" else f"_{loop}"
        results |= {
            f"walker_1e6_steps_per_s_2workers{tail}": w["steps_per_s"],
            f"walker_1e6_generation_steps_per_s_2workers{tail}": w["steps_per_s_generations"],
            f"walker_1e6_es_overhead_fraction{tail}": w["es_fraction"],
            f"walker_1e6_generation_overhead_ratio{tail}": w["overhead"],
            f"walker_1e6_wall_s{tail}": w["wall"],
        }
        print(f"walker co-evolving to 1e6 steps, 2 workers, {loop} loop: {w['steps_per_s']:.0f} "
              f"steps/s over the whole run ({w['wall']:.0f} s, {w['generations']:.0f} "
              f"generations, {w['episode_steps_mean']:.0f} steps an episode); generations alone "
              f"{w['steps_per_s_generations']:.0f} steps/s; median ES share "
              f"{w['es_fraction']:.2%}, wall/(sim/workers) {w['overhead']:.3f}")
    return results


if __name__ == "__main__":
    run()
