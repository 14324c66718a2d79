"""Episodes evaluated in a persistent pool of worker processes, one PyBullet client each.

A task carries everything its episode depends on (brain, body genes, normaliser statistics and its
seeds), so the result is the same whichever worker runs it; results come back in task order.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np

from coevolve import robots
from coevolve.brain import Network, Policy
from coevolve.world import Ending, Simulator, Task, WorldSettings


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
    end: Ending = Ending()  # why it ended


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

    @property
    def robot_task(self) -> Task:
        """The task its episodes run: its own, else the robot's default (found by name, so a
        spawned worker finds a plugin's robot in its own registry)."""
        return self.task or robots.robot(self.robot).task


class Evaluator:
    """Runs episode tasks in this process."""

    def __init__(self, spec: EvaluatorSpec) -> None:
        self.spec = spec
        # by name: a spawned worker finds the robot in its own registry (entry points)
        body = robots.robot(spec.robot).make_body(spec.squash, **dict(spec.body_options))
        self.sim = Simulator(body, spec.world, task=spec.robot_task, camera=spec.camera)
        self.network = Network(self.sim.n_obs, self.sim.n_actions, spec.hidden)

    def __call__(self, task: EpisodeTask) -> EpisodeOutcome:
        t0 = time.perf_counter()
        policy = Policy(self.network, task.brain, task.mean, task.std, noise_seed=task.noise_seed,
                        collect=task.collect, action_noise_std=self.spec.action_noise,
                        max_steps=self.spec.world.max_steps)
        result = self.sim.episode(task.body, policy, task.episode_seed)
        obs_sum, obs_sumsq, count = policy.collected
        return EpisodeOutcome(result.ret, result.steps, obs_sum, obs_sumsq, count,
                              time.perf_counter() - t0, result.end)

    def close(self) -> None:
        self.sim.close()


class WorkerError(RuntimeError):
    """The worker processes cannot evaluate: one could not start (its error is the message), one
    died, or the machine cannot give multiprocessing what it needs."""


_worker: Evaluator | None = None
_start_error: str | None = None  # why this worker has no evaluator

# Signals meant for the run, not its workers: Ctrl-C reaches the terminal's whole process group,
# Slurm sends its time-limit warning (--signal) to every process of a job, and scancel or the time
# limit itself a SIGTERM to each. The run stops its workers itself (the pool's shutdown, after
# their episodes in hand); a worker that died of one of these would take its episode with it, and
# the run would be taken for broken rather than interrupted.
WORKER_IGNORES = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2)


def _start_worker(spec: EvaluatorSpec) -> None:
    """A worker's start: its evaluator, or the error that prevented it, kept for its first task
    to send back (an initializer that raised would end the worker, and multiprocessing's pool
    would start another, forever)."""
    global _worker, _start_error
    for s in WORKER_IGNORES:
        signal.signal(s, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        _worker = Evaluator(spec)
    except Exception as err:  # noqa: BLE001 - any of them: said in the run's one line
        _start_error = f"{type(err).__name__}: {err}"


def _run_task(task: EpisodeTask) -> EpisodeOutcome:
    if _worker is None:
        raise WorkerError(f"a worker process could not start: {_start_error}")
    return _worker(task)


class EvaluationPool:
    """`workers` processes (or this process alone when workers == 1) evaluating episode tasks."""

    def __init__(self, spec: EvaluatorSpec, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"evaluation.workers is {workers}; it must be >= 1")
        self.workers = workers
        self._local: Evaluator | None = None
        self._pool: ProcessPoolExecutor | None = None
        if workers == 1:
            self._local = Evaluator(spec)
        else:
            self._start(spec)

    def _start(self, spec: EvaluatorSpec) -> None:
        """The worker processes, started by spawn: each begins clean (no inherited pybullet
        client, threads or locks) and builds its own evaluator from `spec`."""
        try:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                             initializer=_start_worker, initargs=(spec,))
        except OSError as err:  # its queues' semaphores live in /dev/shm
            raise WorkerError(
                f"cannot start {self.workers} worker processes: multiprocessing cannot make its "
                f"semaphores ({err.strerror or err}; they need a writable /dev/shm with free "
                "space); free /dev/shm, or run with evaluation.workers=1") from None

    def map(self, tasks: list[EpisodeTask]) -> list[EpisodeOutcome]:
        """The outcomes of `tasks`, in their order (whichever worker ran which)."""
        if self._local is not None:
            return [self._local(t) for t in tasks]
        assert self._pool is not None, "the pool is closed"
        try:
            return list(self._pool.map(_run_task, tasks))
        except BrokenProcessPool:
            raise WorkerError("a worker process stopped in the middle of the run (killed, out "
                              "of memory, or crashed; its own error, if any, is above); the "
                              "same command resumes the run") from None

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
            self._local = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> EvaluationPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
