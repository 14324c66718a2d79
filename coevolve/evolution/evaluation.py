"""Episodes evaluated in a persistent pool of worker processes, one PyBullet client each.

A task carries everything its episode depends on (brain, body genes, normaliser statistics and its
seeds), so the result is the same whichever worker runs it; results come back in task order.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from coevolve import robots
from coevolve.brain import Network, Policy
from coevolve.world import Simulator, Task, WorldSettings


@dataclass(frozen=True)
class EpisodeTask:
    brain: np.ndarray
    body: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    episode_seed: np.random.SeedSequence
    noise_seed: np.random.SeedSequence
    collect: bool = False


@dataclass(frozen=True)
class EpisodeOutcome:
    ret: float
    steps: int
    obs_sum: np.ndarray
    obs_sumsq: np.ndarray
    obs_count: float
    seconds: float  # wall time of the episode in its worker (for the overhead benchmark)


@dataclass(frozen=True)
class EvaluatorSpec:
    """What a worker needs to build its simulator and brain; plain data, cheap to send."""

    robot: str
    squash: str
    world: WorldSettings
    hidden: int
    action_noise: float
    task: Task | None = None  # None: the robot's default task
    body_options: tuple[tuple[str, float], ...] = ()  # e.g. (("change_rate", 0.2),)
    camera: bool = True  # False: evolution's workers, which never take a picture (faster loads)


class Evaluator:
    """Runs episode tasks in this process."""

    def __init__(self, spec: EvaluatorSpec) -> None:
        self.spec = spec
        # by name: a spawned worker finds the robot in its own registry (entry points)
        robot = robots.robot(spec.robot)
        body = robot.make_body(spec.squash, **dict(spec.body_options))
        self.sim = Simulator(body, spec.world, task=spec.task or robot.task, camera=spec.camera)
        self.network = Network(self.sim.n_obs, self.sim.n_actions, spec.hidden)

    def __call__(self, task: EpisodeTask) -> EpisodeOutcome:
        t0 = time.perf_counter()
        policy = Policy(self.network, task.brain, task.mean, task.std, noise_seed=task.noise_seed,
                        collect=task.collect, action_noise_std=self.spec.action_noise,
                        max_steps=self.spec.world.max_steps)
        result = self.sim.episode(task.body, policy, task.episode_seed)
        obs_sum, obs_sumsq, count = policy.collected
        return EpisodeOutcome(result.ret, result.steps, obs_sum, obs_sumsq, count,
                              time.perf_counter() - t0)

    def close(self) -> None:
        self.sim.close()


_worker: Evaluator | None = None

# Signals meant for the run, not its workers: Ctrl-C reaches the terminal's whole process group,
# and Slurm sends its time-limit warning (--signal) to every process of a job. The run stops its
# workers itself; a worker that died of one of these would take its episode with it. SIGTERM
# still ends a worker, quietly (it is how the pool stops them).
WORKER_IGNORES = (signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2)


def _init_worker(spec: EvaluatorSpec) -> None:
    global _worker
    for s in WORKER_IGNORES:
        signal.signal(s, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _worker = Evaluator(spec)


def _run_task(task: EpisodeTask) -> EpisodeOutcome:
    assert _worker is not None, "worker not initialised"
    return _worker(task)


class EvaluationPool:
    """`workers` processes (or this process alone when workers == 1) evaluating episode tasks."""

    def __init__(self, spec: EvaluatorSpec, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"evaluation.workers is {workers}; it must be >= 1")
        self.workers = workers
        self._local: Evaluator | None = None
        self._pool: Any = None
        if workers == 1:
            self._local = Evaluator(spec)
        else:
            # spawn: workers start clean (no inherited pybullet client, threads or locks)
            ctx = mp.get_context("spawn")
            self._pool = ctx.Pool(workers, initializer=_init_worker, initargs=(spec,))

    def map(self, tasks: list[EpisodeTask]) -> list[EpisodeOutcome]:
        if self._local is not None:
            return [self._local(t) for t in tasks]
        return self._pool.map(_run_task, tasks, chunksize=1)

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
            self._local = None
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> EvaluationPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
