"""How fast this machine runs each robot's episodes, per core: the figures `coevolve.plan`
projects a campaign's cost from.

An episode costs `episode_seconds + steps × step_seconds` on one core: a fixed part (rebuilding
the body, setting up the policy: what makes the short episodes of early evolution slow per step)
and a part per step (PyBullet's `stepSimulation`, contacts, the network). Two sources:

- **calibration** (the default): real episodes through the `Evaluator` a run's workers build
  (`engine.evaluator_spec`), with a random brain and the robot's fall rules off, so every
  episode runs the length asked; the two figures are fitted from episodes of 10 and 1000 steps of
  three random brains, each with a body of its own (so every episode builds its body, as a
  co-evolving run's do) and each from the same start at both lengths, timed in CPU seconds of
  this process. The bodies lie on the ground after falling: more contacts than a walking walker
  or cheetah has, so their figures err on the slow side (a chain always lies on the ground, as
  it walks). About 10 s for the four robots, cached (in `$XDG_CACHE_HOME/coevolve`, else
  `~/.cache/coevolve`) and measured again when the machine, the packages or the episode code
  change. A core shared with other work runs slower even in CPU seconds (about twice, on a 2-core
  machine with nine busy processes), so a calibration made on a busy machine, or whose repeats
  disagree, is said to be skewed, with why, and not cached. A fixed part that fits below zero is
  taken as zero and is no sign of skew: a chain's first steps cost less than its later ones, so
  its fit comes out below zero on a quiet machine too, and zero prices every episode on the
  slow side;
- **bench.json** (`make bench`): `env_steps_per_s_<robot>` (our episode loop, random actions, no
  network) and `rebuild_ms_<robot>`; a little optimistic, as it leaves the network out.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import os
import platform
import socket
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coevolve.provenance import cpu_model, now
from coevolve.rundir import write_json

SHORT, LONG = 10, 1000  # episode lengths of the calibration: its fixed part, the steady state
EARLY = 100  # an episode of early evolution: the plan's speeds are said at it and at LONG
BODIES = 3  # random brains (and bodies, and start states) timed at both lengths
METHOD = 2  # of the calibration; a cache measured by another one is measured again
SPREAD = 1.5  # repeats whose per-step costs differ more than this many times: timing noise
CACHE_NAME = "throughput.json"
# the code an episode runs: a change to any of it may change the speed
EPISODE_CODE = ("world", "brain", "body", "evolution/evaluation.py")


@dataclass(frozen=True)
class Speed:
    """One robot's episode cost on one core (seconds)."""

    episode_seconds: float  # per episode, whatever its length
    step_seconds: float  # per environment step

    def steps_per_second(self, episode_steps: float) -> float:
        """Env steps per second per core when every episode is `episode_steps` long."""
        return episode_steps / (self.episode_seconds + episode_steps * self.step_seconds)


@dataclass(frozen=True)
class Throughput:
    """Per-robot speeds and where they come from (printed with every plan)."""

    speeds: dict[str, Speed]
    source: str  # e.g. "calibrated on this machine (host, cpu) at ...; cached in ..."
    warnings: tuple[str, ...] = ()  # why the speeds may not be this machine's


@dataclass(frozen=True)
class Calibration:
    """The speeds measured, and why they may be skewed (nothing: they are this machine's)."""

    speeds: dict[str, Speed]
    skew: tuple[str, ...] = ()


def fit(short: float, long: float, short_steps: int = SHORT, long_steps: int = LONG) -> Speed:
    """The line through (short_steps, short s) and (long_steps, long s); a negative fixed part
    (first steps cheaper than later ones, or timing noise) is taken as zero, which errs slow."""
    step = (long - short) / (long_steps - short_steps)
    return Speed(max(0.0, short - step * short_steps), step)


# ------------------------------------------------------------------------------- calibration
def _code_hash() -> str:
    root = Path(__file__).resolve().parent
    files: list[Path] = []
    for part in EPISODE_CODE:
        path = root / part
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def machine_key() -> dict[str, str]:
    """What a cached calibration holds for: the machine, the packages and the episode code."""
    versions = {name: importlib.metadata.version(name) for name in ("numpy", "pybullet")}
    return {"host": socket.gethostname(), "cpu": cpu_model(), "python": platform.python_version(),
            **versions, "episode_code": _code_hash(), "method": METHOD}


def cache_path() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "coevolve" / CACHE_NAME


def _episode_seconds(robot: str, lengths: Sequence[int], bodies: int) -> np.ndarray:
    """CPU seconds of real episodes of exactly each of `lengths` steps on one core (a row per
    random brain, a column per length). Each brain has a body of its own and runs each length
    from the same start, so the shorter episode is the start of the longer one and their
    difference is the cost of the steps between (a fallen body's contacts differ from brain to
    brain, not between them)."""
    from coevolve.brain import Network
    from coevolve.evolution.engine import EvolutionSettings, evaluator_spec
    from coevolve.evolution.evaluation import EpisodeTask, Evaluator
    from coevolve.robots import robot as registered
    from coevolve.world import WorldSettings

    # the fall rules off: a random brain falls at once, and the episode must run its length
    task = dataclasses.replace(registered(robot).task, fall_links=(), min_height=None,
                               max_pitch=None)
    settings = [EvolutionSettings(robot, "coevolving", 0, 1, world=WorldSettings(max_steps=n),
                                  task=task) for n in lengths]
    evaluators = [Evaluator(evaluator_spec(s)) for s in settings]
    try:
        network = Network(task.n_obs, task.n_actions, settings[0].hidden)
        n_genes = len(evaluators[0].sim.body.zeros())
        mean, std = np.zeros(task.n_obs), np.ones(task.n_obs)
        seconds = np.zeros((bodies, len(lengths)))
        for b in range(-1, bodies):  # b = -1 warms up (imports, first build), not counted
            rng = np.random.default_rng(b + 1)
            brain, body = network.init_params(rng), rng.uniform(-0.5, 0.5, n_genes)
            seeds = np.random.SeedSequence([b + 1]), np.random.SeedSequence([b + 1, 1])
            for i, (steps, evaluator) in enumerate(zip(lengths, evaluators, strict=True)):
                cpu = time.process_time()
                out = evaluator(EpisodeTask(brain, body, mean, std, *seeds))
                cpu = time.process_time() - cpu
                if out.steps != steps:
                    raise RuntimeError(f"calibration episode of {robot} ran {out.steps} steps, "
                                       f"not {steps}")
                if b >= 0:
                    seconds[b, i] = cpu
        return seconds
    finally:
        for evaluator in evaluators:
            evaluator.close()


def skew(robot: str, seconds: np.ndarray, short: int, long: int) -> list[str]:
    """Why one robot's calibration (`_episode_seconds` at `short` and `long`) is timing noise
    rather than this machine's speed: repeats whose per-step costs disagree. (A fixed part below
    zero is not one: see the module docstring.)"""
    per_step = (seconds[:, 1] - seconds[:, 0]) / (long - short)
    if per_step.min() <= 0 or per_step.max() / per_step.min() > SPREAD:
        return [f"{robot}: the per-step costs of its {len(per_step)} repeats differ "
                f"({', '.join(f'{1e6 * s:.0f}' for s in per_step)} µs)"]
    return []


def busy() -> list[str]:
    """A machine busier than its cores (1-minute load average): every core shared, slower."""
    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    return [f"the machine was busy (load average {load:.1f} on {cores} cores)"] \
        if load > cores else []


def calibrate(robots: Iterable[str], short: int = SHORT, long: int = LONG,
              bodies: int = BODIES) -> Calibration:
    """Measure each robot's `Speed` on this machine, one core, with the episode code runs use,
    and say whether the measure is skewed."""
    speeds, skewed = {}, []
    for robot in robots:
        seconds = _episode_seconds(robot, (short, long), bodies)
        speeds[robot] = fit(*seconds.mean(axis=0), short, long)
        skewed += skew(robot, seconds, short, long)
    return Calibration(speeds, tuple(busy() + skewed))


def cached(robots: Iterable[str], recalibrate: bool = False,
           path: Path | None = None) -> Throughput:
    """The calibrated speeds of `robots`: from the cache when it holds them for this machine and
    code, else measured now (and cached)."""
    path = path or cache_path()
    key = machine_key()
    data: dict[str, Any] = {}
    if path.exists():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError:
            data = {}
    if data.get("key") != key or recalibrate:
        data = {"key": key, "robots": {}}
    robots = list(dict.fromkeys(robots))
    missing = [r for r in robots if r not in data["robots"]]
    warnings: tuple[str, ...] = ()
    if missing:
        print(f"plan: calibrating {', '.join(missing)} on this machine (one core, about "
              f"{3 * len(missing)} s)...", flush=True)
        measured = calibrate(missing)
        for robot, speed in measured.speeds.items():
            data["robots"][robot] = dataclasses.asdict(speed) | {"measured": now()}
        if measured.skew:  # kept for this plan only: the next one measures again
            warnings = (f"the calibration looks skewed, so it is not cached: "
                        f"{'; '.join(measured.skew)}; plan again on a quieter machine, or "
                        "take the figures of make bench (--bench bench.json)",)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, data)
    speeds = {r: Speed(data["robots"][r]["episode_seconds"], data["robots"][r]["step_seconds"])
              for r in robots}
    when = min(data["robots"][r]["measured"] for r in robots) if robots else "-"
    kept = "not cached" if warnings else f"cached in {path} (--calibrate measures again)"
    source = (f"calibrated on this machine ({key['host']}, {key['cpu']}), one core, at {when}; "
              f"{kept}")
    return Throughput(speeds, source, warnings)


def from_bench(path: Path, robots: Iterable[str]) -> Throughput:
    """Speeds from `make bench`'s figures: its episode loop's steps/s and rebuild time."""
    figures = json.loads(Path(path).read_text())
    speeds = {}
    for robot in robots:
        rate, rebuild = (figures.get(f"env_steps_per_s_{robot}"),
                         figures.get(f"rebuild_ms_{robot}"))
        if not rate or rebuild is None:
            raise ValueError(f"{path} has no env_steps_per_s_{robot} / rebuild_ms_{robot} "
                             "(run `make bench`, or calibrate instead)")
        speeds[robot] = Speed(float(rebuild) / 1e3, 1.0 / float(rate))
    return Throughput(speeds, f"{path} (make bench, {figures.get('started', 'undated')}): the "
                              "episode loop without the network, so a little optimistic")


__all__ = ["EARLY", "LONG", "SHORT", "Calibration", "Speed", "Throughput", "busy", "cached",
           "calibrate", "fit", "from_bench", "machine_key", "skew"]
