"""What a sweep will cost, before it is launched: runs, environment steps, core-hours, wall time.

    python -m coevolve.plan robot=walker,cheetah condition=fixed,coevolving seed='range(20)' \\
        budget=paper [--then <the next sweep's overrides>]... [--cores N] [--workers W]

The overrides are the sweep's own (expanded by Hydra's basic sweeper into the same jobs, each
composed and checked as `python -m coevolve -m` would); `--then` starts a sweep that runs after
the previous one (`make plan` gives `make paper`'s three). The projection assumes the paper-scale
steady state: every episode runs its full `world.max_steps`, so a generation is exactly
(candidates + centroid + post-evaluations) × max_steps steps (OpenAI-ES: 2·es.pairs candidates,
sep-CMA-ES: es.popsize) and a run ends at the first generation at or
past its budget, then re-tests its best. Early generations, whose episodes are short, run slower
per step than that (the table shows both), so a real campaign takes somewhat longer than planned.
Runs are packed `cores // workers` at a time, in the sweep's job order, each on `workers` cores.
"""

from __future__ import annotations

import argparse
import heapq
import math
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from coevolve import throughput
from coevolve.config import CONFIG_DIR, available_cores, plain, register, typed, validate
from coevolve.evolution import optimisers
from coevolve.sweep import expand, is_hydra_override
from coevolve.throughput import Speed, Throughput

THEN = "--then"
ASSUMES = (
    "assumes: every episode runs its full world.max_steps (the paper-scale steady state), so a "
    "generation is (the optimiser's candidates + 1 + post-evaluations) × max_steps steps; early "
    "generations' short episodes are slower per step (the column above), so expect somewhat "
    "more. Not counted: the optimiser's own work and the records (a few %), a core's slowdown "
    "when its neighbours are busy too, and workers idle when a generation's episodes differ in "
    "length.")


@dataclass(frozen=True)
class Job:
    """One run of a sweep, as much of its config as its cost depends on."""

    robot: str
    budget: int  # budget.steps
    episode_steps: int  # world.max_steps: every episode's length in the steady state
    episodes_per_generation: int  # the optimiser's candidates, the centroid, post-evaluations
    final_episodes: int  # the re-test at the end
    workers: int  # cores the run evaluates on (evaluation.workers)
    condition: str = "fixed"

    @property
    def generations(self) -> int:
        """Generations to the budget: the run stops at the first one at or past it."""
        return math.ceil(self.budget / (self.episodes_per_generation * self.episode_steps))

    @property
    def steps(self) -> int:
        """Environment steps the run takes: its generations and the final re-test."""
        episodes = self.generations * self.episodes_per_generation + self.final_episodes
        return episodes * self.episode_steps

    def seconds(self, speed: Speed) -> float:
        """Wall seconds on `workers` cores: each batch of episodes waits for its last round (a
        generation's episodes go to the pool as one batch, the re-test as another)."""
        episode = speed.episode_seconds + self.episode_steps * speed.step_seconds
        rounds = (self.generations * math.ceil(self.episodes_per_generation / self.workers)
                  + math.ceil(self.final_episodes / self.workers))
        return rounds * episode


@dataclass(frozen=True)
class Sweep:
    overrides: tuple[str, ...]
    jobs: tuple[Job, ...]


def makespan(durations: Sequence[float], slots: int) -> float:
    """Wall time of running `durations` in order on `slots` at once, each job taking the first
    slot to free up (how joblib's pool and a Slurm array fill the machine)."""
    free = [0.0] * max(1, slots)
    for d in durations:
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


# ------------------------------------------------------------------------------ the jobs
def sweep_jobs(overrides: Sequence[str], workers: int | None) -> Sweep:
    """Compose and check every job of the sweep. Hydra's own overrides (launcher, sweep dir)
    change where runs go, not what they cost, and are left out; so is the seed, which changes
    no cost the plan can know, so a job is composed once per distinct rest."""
    from hydra import compose, initialize_config_dir

    register()
    task = [o for o in overrides if not is_hydra_override(o)]
    composed: dict[tuple[str, ...], Job] = {}
    jobs = []
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        for job in expand(task):
            rest = tuple(o for o in job if not o.startswith("seed="))
            if rest not in composed:
                cfg = typed(compose(config_name="config", overrides=[*job]))
                validate(cfg)
                c = plain(cfg)
                given = any(o.startswith("evaluation.workers=") for o in job)
                composed[rest] = Job(
                    robot=c["robot"]["name"], budget=c["budget"]["steps"],
                    condition=c["condition"]["name"],
                    episode_steps=c["world"]["max_steps"],
                    episodes_per_generation=(optimisers.settings_of(c["es"])[1].population
                                             + 1 + c["evaluation"]["post_eval_episodes"]),
                    final_episodes=c["evaluation"]["final_episodes"],
                    workers=workers or (c["evaluation"]["workers"] if given else 1))
            jobs.append(composed[rest])
    return Sweep(tuple(overrides), tuple(jobs))


# ----------------------------------------------------------------------------------- report
def duration(seconds: float) -> str:
    """'45 min', '5.3 h', '2.4 days': a wall time at a glance."""
    if seconds < 3600:
        return f"{max(1, round(seconds / 60))} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def steps_text(n: int) -> str:
    """'2.00e10': environment steps in a column."""
    if n < 1000:
        return str(n)
    exponent = math.floor(math.log10(n))
    return f"{n / 10**exponent:.2f}e{exponent}"


def _rows(header: Sequence[str], rows: list[Sequence[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return ["  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                      for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()
            for r in [header, *rows]]


def report(sweeps: Sequence[Sweep], speeds: Throughput, cores: int) -> str:
    """The plan as text: per sweep and robot, then the campaign; with its assumptions."""
    robots = list(dict.fromkeys(j.robot for s in sweeps for j in s.jobs))
    lines = [f"throughput: {speeds.source}", *(f"warning: {w}" for w in speeds.warnings), ""]
    lines += _rows(["per core", f"steps/s, {throughput.LONG}-step episodes",
                    f"steps/s, {throughput.EARLY}-step episodes"],
                   [[r, f"{speeds.speeds[r].steps_per_second(throughput.LONG):,.0f}",
                     f"{speeds.speeds[r].steps_per_second(throughput.EARLY):,.0f}"]
                    for r in robots])
    total_runs = total_steps = 0
    total_core_s = total_wall = 0.0
    for i, sweep in enumerate(sweeps, 1):
        seconds = [j.seconds(speeds.speeds[j.robot]) for j in sweep.jobs]
        slots = cores // max(j.workers for j in sweep.jobs)
        wall = makespan(seconds, slots)
        rows = []
        for robot in dict.fromkeys(j.robot for j in sweep.jobs):
            mine = [(j, s) for j, s in zip(sweep.jobs, seconds, strict=True) if j.robot == robot]
            rows.append([robot, f"{len(mine)}", steps_text(sum(j.steps for j, _ in mine)),
                         f"{sum(s * j.workers for j, s in mine) / 3600:,.1f}",
                         duration(max(s for _, s in mine))])
        steps = sum(j.steps for j in sweep.jobs)
        core_s = sum(s * j.workers for j, s in zip(sweep.jobs, seconds, strict=True))
        rows.append(["total", f"{len(sweep.jobs)}", steps_text(steps), f"{core_s / 3600:,.1f}",
                     duration(max(seconds))])
        workers = sorted({j.workers for j in sweep.jobs})
        lines += ["", f"sweep {i}: {' '.join(sweep.overrides) or '(the defaults)'}",
                  f"  {len(sweep.jobs)} runs, {'/'.join(map(str, workers))} worker(s) each, "
                  f"{min(slots, len(sweep.jobs))} at once on {cores} cores: wall "
                  f"{duration(wall)}"]
        wider = cores // len(sweep.jobs)
        if wider > max(workers):
            lines.append(f"  ({cores - len(sweep.jobs) * max(workers)} cores idle: "
                         f"--workers {wider} would give each run more)")
        lines += ["  " + r for r in _rows(["robot", "runs", "env steps", "core-hours",
                                           "longest run"], rows)]
        total_runs += len(sweep.jobs)
        total_steps += steps
        total_core_s += core_s
        total_wall += wall
    after = " (the sweeps one after another)" if len(sweeps) > 1 else ""
    lines += ["", f"campaign: {total_runs} runs, {steps_text(total_steps)} environment steps, "
                  f"{total_core_s / 3600:,.0f} core-hours; on {cores} cores {duration(total_wall)}"
                  f"{after}", "",
              *textwrap.wrap(ASSUMES, 100)]
    return "\n".join(lines)


# -------------------------------------------------------------------------------------- CLI
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m coevolve.plan",
        usage="%(prog)s OVERRIDE... [--then OVERRIDE...]... [--cores N] [--workers W] "
        "[--calibrate | --bench BENCH_JSON]",
        description="Project a sweep's cost before launching it: runs, environment steps, "
        "core-hours and wall time per robot, from this machine's measured throughput. Give the "
        "sweep's overrides (as to python -m coevolve -m); --then starts a sweep that runs after "
        "the previous one.",
        epilog="example: python -m coevolve.plan robot=walker,cheetah condition=fixed,coevolving "
        "seed='range(20)' budget=paper --cores 128")
    p.add_argument("--cores", type=int, default=None,
                   help="cores the campaign runs on (default: this machine's)")
    p.add_argument("--workers", type=int, default=None,
                   help="evaluation.workers of each run, the cores it takes (default: the "
                   "overrides' evaluation.workers, else 1: one run per core, as "
                   "hydra/launcher=local runs them)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--calibrate", action="store_true",
                        help="measure this machine's throughput again (else the cached one)")
    source.add_argument("--bench", type=Path, default=None, metavar="BENCH_JSON",
                        help="take the throughput from make bench's figures instead")
    return p


def split(argv: Sequence[str]) -> tuple[argparse.Namespace, list[list[str]]]:
    """Options, and each sweep's overrides (the groups between `--then`s)."""
    p = parser()
    args, rest = p.parse_known_args(list(argv))
    groups: list[list[str]] = [[]]
    for token in rest:
        if token == THEN:
            groups.append([])
        elif token.startswith("-"):
            p.error(f"unrecognised option {token}")
        else:
            groups[-1].append(token)
    if len(groups) > 1 and not all(groups):
        p.error(f"{THEN} separates two sweeps' overrides; one side is empty")
    return args, groups


def main(argv: Sequence[str] | None = None) -> int:
    args, groups = split(sys.argv[1:] if argv is None else argv)
    cores = args.cores or available_cores()
    if cores < 1 or (args.workers is not None and args.workers < 1):
        print("plan: --cores and --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        sweeps = [sweep_jobs(g, args.workers) for g in groups]
    except (HydraException, OmegaConfBaseException) as err:  # what the sweep would refuse
        print(f"plan: {err}", file=sys.stderr)
        return 2
    too_wide = [j.workers for s in sweeps for j in s.jobs if j.workers > cores]
    if too_wide:
        print(f"plan: runs of {max(too_wide)} workers do not fit on {cores} cores",
              file=sys.stderr)
        return 2
    robots = list(dict.fromkeys(j.robot for s in sweeps for j in s.jobs))
    try:
        speeds = (throughput.from_bench(args.bench, robots) if args.bench
                  else throughput.cached(robots, recalibrate=args.calibrate))
    except (OSError, ValueError) as err:
        print(f"plan: {err}", file=sys.stderr)
        return 2
    print(report(sweeps, speeds, cores))
    return 0


if __name__ == "__main__":
    from coevolve import numerics

    numerics.ensure_pinned()  # calibrate under the kernels runs compute with
    sys.exit(main())
