"""What a sweep ends with: what each of its jobs did (ran, resumed, extended to a larger budget,
already finished, failed and why), then the state of every run under the sweep directory.

Each job reports to `<sweep dir>/.jobs/<job number>.json` from wherever it ran (this process,
a joblib worker, a Slurm node), so the summary sees failures that left nothing in their run
directory (a refused directory holding another experiment) as well as the others.
"""

from __future__ import annotations

import atexit
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from coevolve import provenance, rundir

log = logging.getLogger("coevolve")


def _jobs(sweep_dir: Path) -> list[dict[str, Any]]:
    """This sweep command's job records; one that cannot be read is said, not skipped."""
    jobs, unreadable = rundir.read_jobs(sweep_dir)
    for problem in unreadable:
        log.warning("%s", problem)
    return jobs


def _name(run_dir: str | None, sweep_dir: Path) -> str:
    if run_dir is None:
        return "?"
    try:
        return str(Path(run_dir).resolve().relative_to(Path(sweep_dir).resolve()))
    except ValueError:
        return str(run_dir)


def _job_outcome(record: dict[str, Any]) -> str:
    if record["status"] == "failed":
        return "failed"
    if record["status"] == "already finished":
        return "already finished"
    return {"new": "ran", "resumed": "resumed", "extended": "extended"}.get(
        record.get("started_as"), "ran")


def summarise(sweep_dir: Path, jobs: list[dict[str, Any]] | None = None,
              complete: bool = True) -> tuple[str, int]:
    """(a readable summary, the number of failed jobs, or of failed runs when no job records).

    `jobs`: this sweep command's job records; `complete`: whether the command reached its end.
    """
    sweep_dir = Path(sweep_dir)
    lines: list[str] = []
    failed_jobs = 0
    if jobs is not None:
        order = ("ran", "resumed", "extended", "already finished", "failed")
        counts = {k: 0 for k in order}
        for j in jobs:
            counts[_job_outcome(j)] += 1
        failed_jobs = counts["failed"]
        head = (f"sweep {sweep_dir}: {len(jobs)} jobs: "
                + ", ".join(f"{counts[k]} {k}" for k in order if counts[k]))
        if jobs and counts["already finished"] == len(jobs):
            head += " (nothing to do)"
        if not complete:
            head = (f"sweep {sweep_dir} stopped before all its jobs reported (see the error "
                    f"above); {len(jobs)} jobs reported")
            if jobs:
                head += ": " + ", ".join(f"{counts[k]} {k}" for k in order if counts[k])
        lines.append(head)
        for j in jobs:
            if j["status"] == "failed":
                lines.append(f"  FAILED {_name(j.get('run'), sweep_dir)}: {j.get('error')}")
    rows, _, warnings = provenance.review([sweep_dir])
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    lines.append(f"{'runs under' if jobs is not None else 'sweep'} {sweep_dir}: {len(rows)} "
                 "runs: " + ", ".join(f"{n} {status}" for status, n in sorted(counts.items())))
    job_failures = {_name(j.get("run"), sweep_dir) for j in jobs or [] if j["status"] == "failed"}
    failed_runs = 0
    for r in rows:
        name = _name(r["run"], sweep_dir)
        if r["status"] == "failed":
            failed_runs += 1
            if name not in job_failures:
                lines.append(f"  FAILED {name}: {r['error']}")
        elif r["status"] == "running" and not complete:
            lines.append(f"  NOT FINISHED {name}: killed, cancelled, or still running on the "
                         "cluster; run the same command again (once it has stopped) to resume")
    lines += [f"  warning: {w}" for w in warnings]
    return "\n".join(lines), failed_jobs if jobs is not None else failed_runs


def expand(overrides: Sequence[str]) -> list[list[str]]:
    """The sweep's jobs, each as its list of overrides, in launch order (Hydra's basic sweeper,
    which the local and Slurm launchers are handed their jobs by)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    (batch,) = BasicSweeper.split_arguments(parsed, None)
    return batch


def is_hydra_override(override: str) -> bool:
    """One of Hydra's own overrides (launcher, sweep dir): where runs go, not what they are."""
    return override.lstrip("+~").startswith(("hydra.", "hydra/"))


def refuse_locked_parents(config: DictConfig) -> None:
    """Refuse, before any job starts, a sweep with a job whose run directory would have to be
    made inside a directory that cannot be written. Hydra's launchers make a job's directory
    before any of coevolve's code runs, so such a job would otherwise stop the whole sweep with
    a traceback, part-way. (A job whose own directory exists but cannot be written fails alone,
    in the run layer.) Jobs are composed only when such a directory exists."""
    sweep_dir = Path(config.hydra.sweep.dir)
    if not rundir.locked_dirs(sweep_dir):
        return
    from hydra.core.global_hydra import GlobalHydra

    params = [f"{k}={v}" for k, v in (config.hydra.sweeper.get("params") or {}).items()]
    try:
        jobs = expand([*params, *config.hydra.overrides.task])
    except Exception:  # noqa: BLE001 - not the basic sweeper's syntax: its own sweeper decides
        return
    loader = GlobalHydra.instance().config_loader()
    blocked: list[tuple[Path, Path]] = []  # (a job's run directory, what stops it)
    for job in jobs:
        try:
            job_cfg = loader.load_sweep_config(master_config=config, sweep_overrides=job)
            run_dir = Path(job_cfg.hydra.sweep.dir) / str(job_cfg.hydra.sweep.subdir)
        except Exception:  # noqa: BLE001 - placed by what only the launcher knows (job.num)
            continue
        where = None if run_dir.exists() else rundir.unwritable(run_dir)
        if where is not None:
            blocked.append((run_dir, where))
    if blocked:
        raise SystemExit(f"coevolve: {rundir.unwritable_message(*blocked[0])}; {len(blocked)} "
                         f"of the sweep's {len(jobs)} jobs would make their run directory "
                         "there, so no job was started")


class SweepSummary(Callback):
    """Hydra callback: each job records what it did; after a multirun, print the summary and
    exit 1 if a job failed. A sweep that stops early (a Slurm job killed, Ctrl-C) still prints
    what it knows on the way out."""

    def __init__(self) -> None:
        self.sweep_dir: Path | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        refuse_locked_parents(config)
        self.sweep_dir = Path(config.hydra.sweep.dir)
        rundir.clear_jobs(self.sweep_dir)  # a previous command's records
        # the summary on the way out reads CSVs with pandas, which starts a thread pool module
        # on first import: impossible once the interpreter is shutting down, so import it now
        import pandas  # noqa: F401

        atexit.register(self._stopped_early)

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        if config.hydra.mode != RunMode.MULTIRUN:
            return
        value = job_return._return_value  # .return_value re-raises a failed job's exception
        if job_return.status == JobStatus.FAILED:
            value = {"status": "failed", "error": f"{type(value).__name__}: {value}"}
        value = value if isinstance(value, dict) else {}
        record = {"job": int(config.hydra.job.num), "run": config.hydra.runtime.output_dir,
                  "overrides": list(job_return.overrides or []),
                  "status": value.get("status", "unknown"),
                  "started_as": value.get("started_as"), "error": value.get("error"),
                  "ended": provenance.now()}
        try:
            rundir.write_job(Path(config.hydra.sweep.dir), record)
        except rundir.WriteError as err:  # never stop the sweep: the summary misses this job
            log.error("job %s (%s) %s: %s", record["job"], record["status"], err,
                      record["error"] or "")

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        self.sweep_dir = None
        text, failed = summarise(sweep_dir, _jobs(sweep_dir))
        print(text, flush=True)
        if failed:
            sys.exit(1)

    def _stopped_early(self) -> None:
        if self.sweep_dir is None:  # the sweep reached its end and printed its summary
            return
        try:
            text, _ = summarise(self.sweep_dir, _jobs(self.sweep_dir), complete=False)
        except Exception as err:  # on the way out: never mask the error that stopped the sweep
            text = f"sweep {self.sweep_dir} stopped early (no summary: {err})"
        print(text, file=sys.stderr, flush=True)
