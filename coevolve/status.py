"""The state of a campaign while it runs, from its run directories alone.

    python -m coevolve.status <sweep or run dir> [...] [--watch [SECONDS]]

One row per run: robot, condition, seed, state, steps done of the budget, best post-evaluation
so far, recent steps per second and ETA; then totals per robot and condition and a projected end
of the whole campaign at the current rate. It reads only what runs write (so it works from a
cluster's login node on the shared file system while jobs run) and writes nothing.

A run is **running** while a process holds its lock. On this host the kernel says so
(/proc/locks, read without touching the lock, so a run starting meanwhile is never refused);
for a lock taken on another host (a Slurm node), the run counts as running only while it keeps
writing (a row, its log or its checkpoint within the last `--stale` minutes), so the lock file a
lost node leaves behind is reported as **interrupted**, like any unfinished run nobody holds.
A run a stop signal ended says which and where (SIGTERM at 12,345 steps); one whose job was
requeued (a Slurm time limit) is **requeued** until its job starts again.
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coevolve import lock, rundir
from coevolve.config import NON_RESULT_KEYS

RUNNING, REQUEUED, INTERRUPTED, FINISHED, FAILED, DAMAGED, PENDING = (
    "running", "requeued", "interrupted", "finished", "failed", "damaged", "pending")
STATES = (RUNNING, REQUEUED, INTERRUPTED, FAILED, DAMAGED, PENDING, FINISHED)
STOPPED = (FINISHED, REQUEUED, INTERRUPTED, FAILED)  # a run nobody runs now
RECENT = 10  # generations over which the recent speed is measured
IDENTITY_KEYS = ("robot.name", "condition.name", "seed", "budget.steps", "budget.name")


@dataclass
class RunStatus:
    path: Path
    robot: str = "?"
    condition: str = "?"
    seed: int | None = None
    state: str = INTERRUPTED
    steps: int = 0
    budget: int | None = None
    best: float = math.nan
    rate: float = math.nan  # recent env steps per second, while running
    error: str | None = None
    notes: list[str] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict, repr=False)
    commit: str | None = None

    @property
    def remaining(self) -> int:
        return 0 if self.state == FINISHED or self.budget is None else max(0,
                                                                          self.budget - self.steps)

    @property
    def eta_seconds(self) -> float:
        if self.state != RUNNING or not self.rate > 0:
            return math.nan
        return self.remaining / self.rate


# ------------------------------------------------------------------------------------ locks
def _last_write(run_dir: Path) -> float:
    names = (rundir.GENERATIONS, rundir.LOG, rundir.CHECKPOINT, rundir.PROVENANCE)
    times = [(run_dir / n).stat().st_mtime for n in names if (run_dir / n).exists()]
    return max(times, default=0.0)


def lock_held(run_dir: Path, held: Mapping[lock.FileId, int], stale_seconds: float,
              now: float) -> bool:
    """Whether a live process runs `run_dir` (see the module docstring)."""
    try:
        if lock.file_id(run_dir / rundir.LOCK) in held:
            return True
    except OSError:
        return False
    holder = lock.holder(run_dir)
    if holder is None or holder.host == socket.gethostname():
        return False  # released (the runner empties it), or held here by nobody: stale
    return now - _last_write(run_dir) < stale_seconds


# ------------------------------------------------------------------------------------ runs
def read_run(run_dir: Path, held: Mapping[lock.FileId, int], stale_seconds: float,
             now: float) -> RunStatus:
    """One run's status: its summary (`rundir.run_summary`), running while a live process holds
    its lock; a damaged file makes it `damaged`, with the reader's one line."""
    run = rundir.run_summary(run_dir)
    s = RunStatus(Path(run_dir), run.robot or "?", run.condition or "?", run.seed,
                  budget=run.budget)
    if run.problems:
        s.state, s.error = DAMAGED, run.problems[0]
        return s
    s.config = {k: v for k, v in run.flat_config.items()
                if not k.startswith(NON_RESULT_KEYS) and k not in IDENTITY_KEYS}
    s.commit = run.commit
    s.steps = run.steps_done or 0
    gens = run.generations
    if gens is not None and len(gens):
        s.best = float(gens["best_post_eval"].iloc[-1])
        tail = gens.tail(RECENT + 1)
        span = float(tail["wall_time"].iloc[-1] - tail["wall_time"].iloc[0])
        if len(tail) > 1 and span > 0:
            s.rate = float(tail["steps"].iloc[-1] - tail["steps"].iloc[0]) / span
        elif "steps_per_second" in gens:
            s.rate = float(gens["steps_per_second"].iloc[-1])
    if lock_held(run_dir, held, stale_seconds, now):
        s.state = RUNNING
        s.notes.append(f"run by {lock.holder(run_dir) or 'another process'}")
    else:
        s.state = {rundir.FINISHED: FINISHED, rundir.FAILED: FAILED}.get(run.state, INTERRUPTED)
        s.error = run.error
        if s.state == INTERRUPTED and run.interruption is not None:  # a stop signal's
            s.notes.append(str(run.stopped))
            s.state = REQUEUED if run.interruption.get("requeued") else INTERRUPTED
    if s.state != RUNNING:
        s.rate = math.nan
    return s


def mark_outliers(runs: list[RunStatus]) -> None:
    """Note the runs of another experiment or older code than most runs in the same tree."""
    if not runs:
        return
    runs = [r for r in runs if r.state not in (PENDING, DAMAGED)]  # a damaged run has no config
    commits = Counter(r.commit for r in runs)
    usual_commit = commits.most_common(1)[0][0] if commits else None
    for group in _groups(runs).values():
        varying = rundir.differing_keys(r.config for r in group)
        usual = {k: Counter(map(rundir.config_value, values)).most_common(1)[0][0]
                 for k, values in varying.items()}
        for i, r in enumerate(group):
            differs = [k for k, values in varying.items()
                       if rundir.config_value(values[i]) != usual[k]]
            if differs:
                shown = ", ".join(f"{k}={r.config.get(k)}" for k in differs[:3])
                r.notes.append(f"other config ({shown}{', ...' if len(differs) > 3 else ''})")
    for r in runs:
        if r.commit and usual_commit and r.commit != usual_commit:
            r.notes.append(f"older or other code ({r.commit[:8]})")


def _groups(runs: Iterable[RunStatus]) -> dict[tuple[str, str], list[RunStatus]]:
    out: dict[tuple[str, str], list[RunStatus]] = {}
    for r in runs:
        out.setdefault((r.robot, r.condition), []).append(r)
    return out


def sweeps_for(target: Path) -> list[tuple[Path, list[str]]]:
    """(directory, latest command's task overrides) of each sweep whose jobs may lie under
    `target`: the sweep it is or lies in (a robot's, condition's or run's folder of it), else
    every sweep below it (a folder of several sweeps). Only sweeps whose multirun.yaml places
    jobs by robot, condition and seed count: elsewhere only Hydra knows where they go."""
    target = Path(target).resolve()
    for candidate in (target, *list(target.parents)[:len(Path(rundir.DEFAULT_SUBDIR).parts)]):
        found = rundir.read_sweep_task(candidate)
        if found is not None:
            return [(candidate, found[0])] if found[1] == rundir.DEFAULT_SUBDIR else []
    below = ((d, rundir.read_sweep_task(d)) for d in rundir.find_sweeps(target))
    return [(d, found[0]) for d, found in below
            if found is not None and found[1] == rundir.DEFAULT_SUBDIR]


def _jobs(sweep_dir: Path, overrides: list[str]) -> Iterable[RunStatus]:
    """Each job of a sweep command, where its run directory goes, with its budget (composed as
    the sweep composes it)."""
    from coevolve import plan, sweep

    task = [o for o in overrides if not sweep.is_hydra_override(o)]
    for job_overrides, job in zip(sweep.expand(task), plan.sweep_jobs(task, None).jobs,
                                  strict=True):
        given = dict(o.split("=", 1) for o in job_overrides if "=" in o)
        seed = int(given.get("seed", 0))
        yield RunStatus(sweep_dir / job.robot / job.condition / f"seed_{seed}", job.robot,
                        job.condition, seed, PENDING, budget=job.budget)


def pending(target: Path, existing: set[Path]) -> tuple[list[RunStatus], dict[Path, int]]:
    """The jobs under `target` of its sweeps' latest commands (`sweeps_for`: Hydra's
    multirun.yaml in `target`, above it or below it) that have no run directory yet; and the
    budget the command gives each run that exists (a larger one extends it)."""
    within = Path(target).resolve()
    jobs = [job for found in sweeps_for(target) for job in _jobs(*found)
            if job.path.is_relative_to(within)]
    return ([job for job in jobs if job.path.resolve() not in existing],
            {job.path.resolve(): job.budget for job in jobs if job.path.resolve() in existing})


def mark_extensions(runs: list[RunStatus], budgets: dict[Path, int]) -> None:
    """A run that stopped (finished, requeued, interrupted or failed) below the budget its
    sweep's latest command gives it is still to do: that command extends it (docs/running.md,
    "Runs that grow")."""
    for r in runs:
        target = budgets.get(r.path.resolve())
        if r.state in STOPPED and target and r.budget and target > r.budget:
            r.notes.append(f"the sweep extends it from {r.budget:,} to {target:,} steps")
            r.state = PENDING if r.state == FINISHED else r.state
            r.budget = target


def collect(dirs: rundir.Dirs, stale_minutes: float = 15.0) -> list[RunStatus]:
    """Every run under `dirs` (a directory or several), and the jobs of their sweeps' latest
    commands not started yet."""
    dirs = rundir.as_dirs(dirs)
    now = time.time()
    held = lock.held()
    found = rundir.find_runs(dirs)
    runs = [read_run(d, held, stale_minutes * 60.0, now) for d in found]
    existing = {d.resolve() for d in found}
    for d in dirs:
        try:
            new, budgets = pending(Path(d), existing)
            listed = {r.path.resolve() for r in runs}  # a sweep and a folder of it both named
            runs += [r for r in new if r.path.resolve() not in listed]
            mark_extensions(runs, budgets)
        except (rundir.RunDirError, ValueError) as err:  # a sweep whose jobs no longer compose
            print(f"status: {d}: the jobs not started yet are not shown ({err})",
                  file=sys.stderr)
    mark_outliers(runs)
    return sorted(runs, key=lambda r: (r.robot, r.condition, -1 if r.seed is None else r.seed,
                                       str(r.path)))


# ---------------------------------------------------------------------------------- report
def duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "-"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    d, h = divmod(h, 24)
    return f"{d}d {h:02d}:{m:02d}" if d else f"{h}:{m:02d}:{s:02d}"


def _pct(done: int, budget: int | None) -> str:
    return f"{100 * min(1.0, done / budget):5.1f}%" if budget else "    ?"


def render(runs: list[RunStatus], dirs: rundir.Dirs) -> str:
    """The status table, the totals and the campaign's projected end."""
    if not runs:
        return "no runs under " + ", ".join(map(str, rundir.as_dirs(dirs)))
    lines = [f"{'robot':8} {'condition':11} {'seed':>4}  {'state':11} {'steps':>11} "
             f"{'budget':>11} {'done':>6}  {'best':>9} {'steps/s':>8} {'ETA':>10}  notes"]
    for r in runs:
        notes = list(r.notes)
        if r.error:
            notes.append(r.error)
        seed = "?" if r.seed is None else str(r.seed)
        rate = f"{r.rate:8.0f}" if math.isfinite(r.rate) else f"{'-':>8}"
        best = f"{r.best:9.2f}" if math.isfinite(r.best) else f"{'-':>9}"
        budget = f"{r.budget:11d}" if r.budget else f"{'?':>11}"
        lines.append(f"{r.robot:8} {r.condition:11} {seed:>4}  {r.state:11} {r.steps:11d} "
                     f"{budget} {_pct(r.steps, r.budget):>6}  {best} {rate} "
                     f"{duration(r.eta_seconds):>10}  {'; '.join(notes)}".rstrip())
    lines += ["", f"{'robot':8} {'condition':11} {'runs':>4}  {'states':40} {'steps done':>12} "
              f"{'of':>12} {'done':>6}"]
    for (robot, condition), group in sorted(_groups(runs).items()):
        counts = Counter(r.state for r in group)
        states = ", ".join(f"{counts[s]} {s}" for s in STATES if counts[s])
        done = sum(r.steps if r.state != FINISHED else max(r.steps, r.budget or 0)
                   for r in group)
        total = sum(r.budget or 0 for r in group)
        lines.append(f"{robot:8} {condition:11} {len(group):4d}  {states:40} {done:12d} "
                     f"{total:12d} {_pct(done, total):>6}")
    remaining = sum(r.remaining for r in runs if r.state != DAMAGED)
    rate = sum(r.rate for r in runs if r.state == RUNNING and math.isfinite(r.rate))
    n_running = sum(r.state == RUNNING for r in runs)
    lines.append("")
    if remaining == 0:
        lines.append("campaign: 1 run finished" if len(runs) == 1
                     else f"campaign: all {len(runs)} runs finished")
    elif rate > 0:
        end = time.time() + remaining / rate
        lines.append(f"campaign: {remaining:,} steps to go at {rate:,.0f} steps/s ({n_running} "
                     f"running): about {duration(remaining / rate)}, ending around "
                     f"{time.strftime('%Y-%m-%d %H:%M', time.localtime(end))} (if the runs "
                     "still to start get the same speed)")
    else:
        lines.append(f"campaign: {remaining:,} steps to go and nothing running: run the "
                     "sweep's command again to resume it")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m coevolve.status", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="+", metavar="DIR", help="sweep or run directories")
    p.add_argument("--watch", nargs="?", type=float, const=30.0, default=None,
                   metavar="SECONDS", help="refresh every SECONDS (default 30) until Ctrl-C")
    p.add_argument("--stale", type=float, default=15.0, metavar="MINUTES",
                   help="a lock taken on another host counts as running only if the run wrote "
                   "something within this many minutes (default: %(default)s)")
    args = p.parse_args(argv)
    try:
        while True:
            text = render(collect(args.dirs, args.stale), args.dirs)
            if args.watch is None:
                print(text)
                return 0
            print("\033[2J\033[H" + time.strftime("%H:%M:%S  ") + text, flush=True)
            time.sleep(args.watch)
    except FileNotFoundError as err:
        print(f"status: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
