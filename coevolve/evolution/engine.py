"""One evolutionary run: an optimiser over the genome (OpenAI-ES by default, es=<name> another
registered one), generation by generation, to a step budget.

Per generation (docs/evolution.md, One generation): normaliser statistics, the genes the
condition evolves now, the optimiser's candidates (OpenAI-ES: 2B mirrored ones) and its centroid
(one episode each), the optimiser's update, a post-evaluation of the generation's best (best
candidate, or the centroid if it scored higher) over fixed episodes, and the best individual so
far by post-evaluation.
Every episode counts toward the budget; the run stops at the end of the generation that crosses it
and re-tests its best individual on fresh episodes.

The engine owns only its checkpoint; everything else it reports to a `Recorder`.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from coevolve import robots
from coevolve.brain import Network, Normaliser
from coevolve.evolution import optimisers
from coevolve.evolution.conditions import Condition, condition
from coevolve.evolution.es import ESSettings
from coevolve.evolution.evaluation import (
    EpisodeOutcome,
    EpisodeTask,
    EvaluationPool,
    EvaluatorSpec,
)
from coevolve.evolution.genome import Genome
from coevolve.evolution.seeds import CENTROID, Purpose, Seeding, chance, run_stream, seed_for
from coevolve.rundir import CHECKPOINT, read_checkpoint, write_checkpoint
from coevolve.world import Task, WorldSettings

log = logging.getLogger("coevolve")
RATE_WINDOW = 10  # generations over which the log's steps/s is measured


@dataclass(frozen=True)
class EvolutionSettings:
    robot: str
    condition: str
    seed: int
    budget_steps: int
    workers: int = 1
    es: Any = field(default_factory=ESSettings)  # the optimiser's settings
    hidden: int = 50
    action_noise: float = 0.01
    normaliser_fraction: float = 0.01
    post_eval_episodes: int = 3
    final_episodes: int = 10
    variation_every: int = 100_000
    checkpoint_seconds: float = 60.0
    squash: str = "tanh"
    world: WorldSettings = field(default_factory=WorldSettings)
    source_body: tuple[float, ...] | None = None  # pre_evolved: the frozen body genes
    task: Task | None = None  # None: the robot's default task
    body_options: tuple[tuple[str, float], ...] = ()  # the body's variation ranges
    seeding: Seeding = "independent"  # salt the seed with the condition, or share it ("paired")
    condition_options: tuple[tuple[str, Any], ...] = ()  # the condition's own settings
    optimiser: str = optimisers.DEFAULT  # a registered optimiser, whose settings `es` holds

    def __post_init__(self) -> None:
        if self.budget_steps <= 0:
            raise ValueError(f"budget.steps is {self.budget_steps}; it must be > 0")
        if self.workers < 1:
            raise ValueError(f"evaluation.workers is {self.workers}; it must be >= 1")
        if self.robot not in robots.ROBOTS:
            raise ValueError(f"unknown robot {self.robot!r}; allowed: {', '.join(robots.names())}")
        run_stream(self.seed, self.condition, self.seeding)  # refuses an unknown seeding
        condition(self.condition).configured(dict(self.condition_options))  # and its options
        settings = optimisers.optimiser(self.optimiser).settings
        if not isinstance(self.es, settings):
            raise ValueError(f"es is a {type(self.es).__name__}; optimiser {self.optimiser} "
                             f"takes {settings.__name__}")

    @property
    def episodes_per_generation(self) -> int:
        """The optimiser's candidates, its centroid and the post-evaluations."""
        return self.es.population + 1 + self.post_eval_episodes

    @property
    def condition_rules(self) -> Condition:
        """The run's condition, with its own settings."""
        return condition(self.condition).configured(dict(self.condition_options))

    @property
    def stream(self) -> tuple[int, ...]:
        """The entropy words every random draw of this run starts with."""
        return run_stream(self.seed, self.condition, self.seeding)


def evaluator_spec(s: EvolutionSettings, camera: bool = False) -> EvaluatorSpec:
    """What a run's episodes are built from: its robot, world and brain; `camera` for a renderer
    (the run's own workers never draw)."""
    return EvaluatorSpec(s.robot, s.squash, s.world, s.hidden, s.action_noise, s.task,
                         s.body_options, camera=camera)


@dataclass
class Individual:
    brain: np.ndarray
    body: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    generation: int
    post_eval: float

    def arrays(self) -> dict[str, np.ndarray]:
        return {"brain": self.brain, "body_genes": self.body, "norm_mean": self.mean,
                "norm_std": self.std, "generation": np.array(self.generation),
                "post_eval": np.array(self.post_eval)}

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray] | np.lib.npyio.NpzFile) -> Individual:
        return cls(np.array(a["brain"]), np.array(a["body_genes"]), np.array(a["norm_mean"]),
                   np.array(a["norm_std"]), int(a["generation"]), float(a["post_eval"]))


class Recorder(Protocol):
    """Where a run reports what it does (the run directory's files, in coevolve.records)."""

    def resume(self, generations: int, steps: int) -> None: ...
    def generation(self, row: dict[str, float | int | str]) -> None: ...
    def variation(self, row: dict[str, float | int]) -> None: ...
    def best(self, individual: Individual) -> None: ...
    def final(self, result: dict[str, object]) -> None: ...


@dataclass
class Timings:
    """Wall-clock split of the run so far (not part of any result; for benchmarks and logs)."""

    generations: list[float] = field(default_factory=list)
    es: list[float] = field(default_factory=list)
    # simulation seconds of the episodes run during each generation's wall time (with the
    # post-evaluation overlapped, that includes the next generation's candidates)
    episode_seconds: list[float] = field(default_factory=list)


class Evolution:
    """A run that can be stopped at any moment and resumed to the same result."""

    def __init__(self, settings: EvolutionSettings, state_dir: Path, recorder: Recorder) -> None:
        self.s = settings
        self.state_dir = Path(state_dir)
        self.recorder = recorder
        robot = robots.robot(settings.robot)
        body = robot.make_body(settings.squash, **dict(settings.body_options))
        task = evaluator_spec(settings).robot_task
        self.network = Network(task.n_obs, task.n_actions, settings.hidden)
        source = None if settings.source_body is None else np.array(settings.source_body)
        self.genome = Genome.make(settings.condition_rules, self.network.n_params, body.n_genes,
                                  source)
        if source is not None:
            body.check(source)
        self.timings = Timings()
        # (generation, steps) of the checkpoint on disk, and the state at the end of the last
        # completed generation
        self.kept: tuple[int, int] | None = None
        self._completed: dict[str, np.ndarray] | None = None
        # (steps simulated, wall seconds) of the last generations, for the log's rate
        self._recent: deque[tuple[int, float]] = deque(maxlen=RATE_WINDOW)

    # ------------------------------------------------------------------------------- state
    def _fresh(self) -> None:
        rng = np.random.default_rng(seed_for(self.s.stream, Purpose.BRAIN_INIT))
        x0 = self.genome.initial(self.network.init_params(rng))
        stream = self.s.stream
        self.es = optimisers.optimiser(self.s.optimiser).start(x0, self.s.es, seed=stream[0],
                                                               salt=stream[1:])
        self.normaliser = Normaliser(self.network.n_in)
        self.steps = 0
        self.best: Individual | None = None
        mean, std = self.normaliser.stats()
        brain, body = self.genome.split(x0)
        self.snapshot = Individual(brain.copy(), body.copy(), mean, std, 0, -math.inf)
        self.centroid_snapshot = x0.copy()
        self.next_variation = self.s.variation_every
        self.wall_offset = 0.0
        self.finished = False

    def _state(self) -> dict[str, np.ndarray]:
        """What a checkpoint taken now holds (copies: later generations do not change it)."""
        state: dict[str, np.ndarray] = {f"es_{k}": v for k, v in self.es.state_dict().items()}
        state |= {f"norm_{k}": np.asarray(v) for k, v in self.normaliser.state_dict().items()}
        state |= {f"snap_{k}": v for k, v in self.snapshot.arrays().items()}
        if self.best is not None:
            state |= {f"best_{k}": v for k, v in self.best.arrays().items()}
        state |= {"steps": np.array(self.steps), "next_variation": np.array(self.next_variation),
                  "centroid_snapshot": self.centroid_snapshot,
                  "wall_time": np.array(self.wall_offset + time.monotonic() - self._t0),
                  "finished": np.array(self.finished)}
        return {k: np.array(v, copy=True) for k, v in state.items()}

    def _save(self) -> None:
        self._completed = self._state()
        self._write(self._completed)

    def _write(self, state: dict[str, np.ndarray]) -> None:
        write_checkpoint(self.state_dir, state)
        self.kept = (int(state["es_generation"]), int(state["steps"]))
        self._last_save = time.monotonic()

    def _keep_completed(self) -> None:
        """On the way out of a run stopped part-way (a signal, an error): checkpoint its last
        completed generation, if that is newer than the checkpoint on disk. It is the state a
        checkpoint at that generation's end would have held (taken there, as the periodic
        ones are), so a resume from it gives the same rows; the generation in progress is
        computed again."""
        state = self._completed
        if state is None or self.kept == (int(state["es_generation"]), int(state["steps"])):
            return
        try:
            self._write(state)
        except Exception as err:  # noqa: BLE001 - a full disk: the error that stopped it counts
            log.warning("the last completed generation could not be checkpointed (%s); the "
                        "run resumes from its checkpoint before", err)
            return

    def _load(self, a: dict[str, np.ndarray]) -> bool:
        """Take the state of a checkpoint's arrays (KeyError or ValueError if it lacks one)."""
        self._fresh()
        self.es.load_state_dict({k[3:]: v for k, v in a.items() if k.startswith("es_")})
        self.normaliser = Normaliser.from_state(
            {k[5:]: v for k, v in a.items() if k.startswith("norm_")})
        self.snapshot = Individual.from_arrays({k[5:]: v for k, v in a.items()
                                                if k.startswith("snap_")})
        if "best_brain" in a:
            self.best = Individual.from_arrays({k[5:]: v for k, v in a.items()
                                                if k.startswith("best_")})
        self.steps = int(a["steps"])
        self.next_variation = int(a["next_variation"])
        self.centroid_snapshot = a["centroid_snapshot"]
        self.wall_offset = float(a["wall_time"])
        self.finished = bool(a["finished"])
        self.kept = (self.es.generation, self.steps)
        return True

    # --------------------------------------------------------------------------------- run
    def run(self) -> dict[str, object] | None:
        """Evolve until the budget is spent (or resume to it); return the final re-test."""
        self._t0 = time.monotonic()
        if read_checkpoint(self.state_dir, self._load):
            if self.finished and self.steps >= self.s.budget_steps:
                log.info("run already finished (%d generations, %d steps): nothing to do",
                         self.es.generation, self.steps)
                return None
            if self.finished:  # a larger budget: the generations a run to it would go on with
                log.info("extending the finished run from %d steps (generation %d) to a budget "
                         "of %d", self.steps, self.es.generation, self.s.budget_steps)
                self.finished = False
            else:
                log.info("resuming at generation %d, %d steps", self.es.generation, self.steps)
        else:
            self._fresh()
        self.recorder.resume(self.es.generation, self.steps)
        if self.best is not None:
            self.recorder.best(self.best)
        self._last_save = time.monotonic()
        try:
            with EvaluationPool(evaluator_spec(self.s), self.s.workers) as pool:
                ahead = None
                while self.steps < self.s.budget_steps:
                    ahead = self._generation(pool, ahead)
                    self._completed = self._state()
                    if time.monotonic() - self._last_save >= self.s.checkpoint_seconds:
                        self._write(self._completed)
                self._save()
                result = self._final(pool)
        except BaseException:
            self._keep_completed()
            raise
        self.finished = True
        self._save()
        return result

    def _task(self, x: np.ndarray, mean: np.ndarray, std: np.ndarray,
              episode: np.random.SeedSequence, noise: np.random.SeedSequence,
              collect: bool) -> EpisodeTask:
        brain, body = self.genome.split(x)
        return EpisodeTask(brain, body, mean, std, episode, noise, collect)

    def _collect(self, g: int, k: int) -> bool:
        return chance(self.s.stream, Purpose.NORMALISER, g, k) < self.s.normaliser_fraction

    def _post_eval_tasks(self, x: np.ndarray, mean: np.ndarray, std: np.ndarray,
                         g: int) -> list[EpisodeTask]:
        # the same episodes every generation, as in the reference (seed + 100000)
        stream = self.s.stream
        return [self._task(x, mean, std, seed_for(stream, Purpose.POST_EVAL, e),
                           seed_for(stream, Purpose.POST_EVAL, e, 1),
                           self._collect(g, -2 - e))
                for e in range(self.s.post_eval_episodes)]

    def _candidate_tasks(self, g: int, mean: np.ndarray, std: np.ndarray) -> list[EpisodeTask]:
        """Generation g's episodes: its candidates, then the centroid."""
        seed = self.s.stream
        genomes = [*self.es.ask(), self.es.centroid]
        indices = [*range(len(genomes) - 1), CENTROID]
        return [self._task(x, mean, std, seed_for(seed, Purpose.EPISODE, g, k),
                           seed_for(seed, Purpose.ACTION_NOISE, g, k), self._collect(g, k))
                for k, x in zip(indices, genomes, strict=True)]

    def _generation(self, pool: EvaluationPool,
                    ahead: list[EpisodeOutcome] | None) -> list[EpisodeOutcome] | None:
        """Run generation g (its candidate episodes may already be in `ahead`).

        Its post-evaluation goes to the pool together with generation g+1's candidates whenever
        that cannot change a result: g+1 will surely run (the budget cannot be crossed before)
        and no post-evaluation episode feeds the normaliser, so g+1's statistics are known. The
        workers then never wait on a batch of three episodes. Returns g+1's outcomes, if run.
        """
        t_start = time.monotonic()
        g = self.es.generation
        if ahead is None:  # the genes this generation evolves (ahead: known to be all of them)
            self.es.set_mask(self.genome.mask(self.steps))
        t_es = time.perf_counter()
        mean, std = self.normaliser.stats()
        candidates = self.es.ask()
        centroid = self.es.centroid
        es_seconds = time.perf_counter() - t_es
        outcomes = ahead if ahead is not None else pool.map(self._candidate_tasks(g, mean, std))
        evaluated = [] if ahead is not None else outcomes  # episodes run in this call
        fitness = np.array([o.ret for o in outcomes[:-1]])
        centroid_fit = outcomes[-1].ret
        k_best = len(fitness) - 1 - int(np.argmax(fitness[::-1]))  # ties: the latest index
        from_centroid = centroid_fit > fitness[k_best]
        chosen = centroid if from_centroid else candidates[k_best]

        t_es = time.perf_counter()
        self.es.tell(fitness)
        for o in outcomes:  # in task order: the sums do not depend on the workers
            self.normaliser.add(o.obs_sum, o.obs_sumsq, o.obs_count)
        es_seconds += time.perf_counter() - t_es

        post_tasks = self._post_eval_tasks(chosen, mean, std, g)
        reach = (self.steps + sum(o.steps for o in outcomes)
                 + len(post_tasks) * self.s.world.max_steps)
        ahead = None
        if (reach < self.s.budget_steps and not any(t.collect for t in post_tasks)
                and not self.genome.condition.masks_vary):
            next_tasks = self._candidate_tasks(g + 1, *self.normaliser.stats())
            results = pool.map(post_tasks + next_tasks)
            post, ahead = results[: len(post_tasks)], results[len(post_tasks):]
            evaluated = evaluated + results
        else:
            post = pool.map(post_tasks)
            evaluated = evaluated + post
        for o in post:
            self.normaliser.add(o.obs_sum, o.obs_sumsq, o.obs_count)
        outcomes = outcomes + post
        post_eval = float(np.mean([o.ret for o in post]))

        steps = sum(o.steps for o in outcomes)
        self.steps += steps
        if self.best is None or post_eval > self.best.post_eval:
            brain, body = self.genome.split(chosen)
            self.best = Individual(brain.copy(), body.copy(), mean, std, g + 1, post_eval)
            self.recorder.best(self.best)
        self._variation()

        wall = time.monotonic() - t_start
        theta = self.es.centroid
        _, body_genes = self.genome.split(theta)
        row = {
            "generation": g + 1, "steps": self.steps,
            "fitness_best": float(fitness.max()), "fitness_mean": float(fitness.mean()),
            "fitness_centroid": float(centroid_fit), "post_eval": post_eval,
            "best_post_eval": self.best.post_eval,
            "post_eval_source": "centroid" if from_centroid else "candidate",
            "episodes": len(outcomes), "episode_steps_mean": steps / len(outcomes),
            "weight_size": float(np.abs(theta).mean()),
            "body_gene_abs_mean": float(np.abs(body_genes).mean()) if body_genes.size else 0.0,
            "wall_time": self.wall_offset + time.monotonic() - self._t0,
            "steps_per_second": steps / wall if wall > 0 else 0.0,
        }
        self.recorder.generation(row)
        self.timings.generations.append(wall)
        self.timings.es.append(es_seconds)
        self.timings.episode_seconds.append(sum(o.seconds for o in evaluated))
        self._recent.append((sum(o.steps for o in evaluated), wall))
        rate = self._rate()
        eta = (self.s.budget_steps - self.steps) / max(rate, 1e-9)
        log.info("gen %d | steps %d/%d (%.0f%%) | best %.2f mean %.2f | post %.2f (best %.2f) "
                 "| %.0f steps/s | ETA %s", g + 1, self.steps, self.s.budget_steps,
                 100 * min(1.0, self.steps / self.s.budget_steps), row["fitness_best"],
                 row["fitness_mean"], post_eval, self.best.post_eval, rate,
                 _duration(max(0.0, eta)))
        return ahead

    def _rate(self) -> float:
        """Environment steps per second over the last RATE_WINDOW generations, counting the
        steps simulated in their wall time: episodes computed ahead count in the generation
        that ran them (a generation whose candidates came ahead simulates only its
        post-evaluation, and would otherwise show its candidates' steps over that short time)."""
        steps = sum(n for n, _ in self._recent)
        seconds = sum(t for _, t in self._recent)
        return steps / seconds if seconds > 0 else 0.0

    def _variation(self) -> None:
        """Every `variation_every` steps: mean |change| of brain and body genes since the last
        snapshot, for the best individual (the paper's Figure 3) and for the centroid (what the
        released code measured)."""
        if self.steps < self.next_variation:
            return
        assert self.best is not None
        best, prev = self.best, self.snapshot
        centroid = self.es.centroid
        n = self.genome.n_brain
        c_prev = self.centroid_snapshot
        body_now, body_prev = centroid[n:], c_prev[n:]
        self.recorder.variation({
            "steps": self.steps,
            "control_variation": float(np.abs(best.brain - prev.brain).mean()),
            "body_variation": float(np.abs(best.body - prev.body).mean()),
            "control_variation_centroid": float(np.abs(centroid[:n] - c_prev[:n]).mean()),
            "body_variation_centroid": (float(np.abs(body_now - body_prev).mean())
                                        if body_now.size else 0.0),
        })
        self.snapshot = Individual(best.brain.copy(), best.body.copy(), best.mean, best.std,
                                   best.generation, best.post_eval)
        self.centroid_snapshot = centroid
        while self.next_variation <= self.steps:
            self.next_variation += self.s.variation_every

    def _final(self, pool: EvaluationPool) -> dict[str, object]:
        """Re-test the best individual on episodes whose seeds evolution never used."""
        assert self.best is not None
        b = self.best
        x = np.concatenate([b.brain, b.body]) if self.genome.evolves_body else b.brain
        stream = self.s.stream
        seeds = [seed_for(stream, Purpose.FINAL_TEST, e) for e in range(self.s.final_episodes)]
        tasks = [self._task(x, b.mean, b.std, s, seed_for(stream, Purpose.FINAL_TEST, e, 1),
                            False) for e, s in enumerate(seeds)]
        returns = [o.ret for o in pool.map(tasks)]
        result: dict[str, object] = {
            "episodes": len(returns), "mean": float(np.mean(returns)),
            "std": float(np.std(returns)), "returns": returns,
            "seeds": [list(map(int, s.entropy)) if isinstance(s.entropy, list | tuple)
                      else [int(s.entropy)] for s in seeds],
            "best_generation": b.generation, "best_post_eval": b.post_eval,
            "steps": self.steps, "generations": self.es.generation,
            "budget_steps": self.s.budget_steps,
        }
        self.recorder.final(result)
        log.info("finished: %d generations, %d steps; best post-evaluation %.2f; re-test on %d "
                 "fresh episodes %.2f ± %.2f", self.es.generation, self.steps, b.post_eval,
                 len(returns), result["mean"], result["std"])
        return result


def _duration(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}"


__all__ = ["CHECKPOINT", "EpisodeOutcome", "Evolution", "EvolutionSettings", "Individual",
           "Recorder", "Timings", "evaluator_spec"]
