"""How fast this machine runs each robot's episodes, per core: the figures `coevolve.plan`
projects a campaign's cost from.

An episode costs `episode_seconds + steps × step_seconds` on one core: a fixed part (rebuilding
the body, setting up the policy: what makes the short episodes of early evolution slow per step)
and a part per step (PyBullet's `stepSimulation`, contacts, the network). Two sources:

- **calibration** (the default): real episodes through the `Evaluator` evolution's workers use,
  with a random brain and the robot's fall rules off, so every episode runs the length asked; the
  two figures are fitted from episodes of 100 and 1000 steps of three random brains, each from
  the same start at both lengths, timed in CPU seconds of this process (a core's work, whatever
  else the machine runs meanwhile). The bodies lie on the ground after falling: more contacts than
  a walking walker or cheetah has, so their figures err on the slow side (a chain always lies on
  the ground, as it walks). About 10 s for the four robots, cached (in `$XDG_CACHE_HOME/coevolve`,
  else `~/.cache/coevolve`) and measured again when the machine, the packages or the episode code
  change;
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

from coevolve.provenance import now
from coevolve.rundir import write_json

SHORT, LONG = 100, 1000  # episode lengths of the calibration: early evolution, the steady state
BODIES = 3  # random brains (and start states) timed at both lengths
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


def fit(short: float, long: float, short_steps: int = SHORT, long_steps: int = LONG) -> Speed:
    """The line through (short_steps, short s) and (long_steps, long s); a negative fixed part
    (timing noise) is taken as zero."""
    step = (long - short) / (long_steps - short_steps)
    return Speed(max(0.0, short - step * short_steps), step)


# ------------------------------------------------------------------------------- calibration
def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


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
    return {"host": socket.gethostname(), "cpu": _cpu(), "python": platform.python_version(),
            **versions, "episode_code": _code_hash()}


def cache_path() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "coevolve" / CACHE_NAME


def _episode_seconds(robot: str, lengths: Sequence[int], bodies: int) -> list[float]:
    """Mean CPU time of real episodes of exactly each of `lengths` steps on one core, over
    `bodies` random brains and start states. Each brain runs each length from the same start,
    so the shorter episode is the start of the longer one and their difference is the cost of
    the steps between (a fallen body's contacts differ from brain to brain, not between them)."""
    from coevolve.brain import Network
    from coevolve.config import BrainConfig
    from coevolve.evolution.evaluation import EpisodeTask, Evaluator, EvaluatorSpec
    from coevolve.robots import robot as registered
    from coevolve.world import WorldSettings

    # the fall rules off: a random brain falls at once, and the episode must run its length
    task = dataclasses.replace(registered(robot).task, fall_links=(), min_height=None,
                               max_pitch=None)
    brain_cfg = BrainConfig()
    evaluators = [Evaluator(EvaluatorSpec(robot, "tanh", WorldSettings(max_steps=n),
                                          brain_cfg.hidden, brain_cfg.action_noise, task))
                  for n in lengths]
    try:
        network = Network(task.n_obs, task.n_actions, brain_cfg.hidden)
        body, mean, std = evaluators[0].sim.body.zeros(), np.zeros(task.n_obs), np.ones(task.n_obs)
        totals = [0.0] * len(lengths)
        for b in range(-1, bodies):  # b = -1 warms up (imports, first build), not counted
            brain = network.init_params(np.random.default_rng(b + 1))
            seeds = np.random.SeedSequence([b + 1]), np.random.SeedSequence([b + 1, 1])
            for i, (steps, evaluator) in enumerate(zip(lengths, evaluators, strict=True)):
                cpu = time.process_time()
                out = evaluator(EpisodeTask(brain, body, mean, std, *seeds))
                cpu = time.process_time() - cpu
                if out.steps != steps:
                    raise RuntimeError(f"calibration episode of {robot} ran {out.steps} steps, "
                                       f"not {steps}")
                if b >= 0:
                    totals[i] += cpu / bodies
        return totals
    finally:
        for evaluator in evaluators:
            evaluator.close()


def calibrate(robots: Iterable[str], short: int = SHORT, long: int = LONG,
              bodies: int = BODIES) -> dict[str, Speed]:
    """Measure each robot's `Speed` on this machine, one core, with the episode code runs use."""
    return {robot: fit(*_episode_seconds(robot, (short, long), bodies), short, long)
            for robot in robots}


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
    if missing:
        print(f"plan: calibrating {', '.join(missing)} on this machine (one core, about "
              f"{3 * len(missing)} s)...", flush=True)
        for robot, speed in calibrate(missing).items():
            data["robots"][robot] = dataclasses.asdict(speed) | {"measured": now()}
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, data)
    speeds = {r: Speed(data["robots"][r]["episode_seconds"], data["robots"][r]["step_seconds"])
              for r in robots}
    when = min(data["robots"][r]["measured"] for r in robots) if robots else "-"
    source = (f"calibrated on this machine ({key['host']}, {key['cpu']}), one core, at {when}; "
              f"cached in {path} (--calibrate measures again)")
    return Throughput(speeds, source)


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


__all__ = ["LONG", "SHORT", "Speed", "Throughput", "cached", "calibrate", "fit", "from_bench",
           "machine_key"]
