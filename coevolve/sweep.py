"""What a sweep ends with: what each of its jobs did (ran, resumed, extended to a larger budget,
already finished, being run elsewhere, failed and why; requeued how many times), then the state
of every run under the sweep directory; and its exit code.

Each job reports to `<sweep dir>/.jobs/<command>/<job number>.json` from wherever it ran (this
process, a joblib worker, a Slurm node), so the summary sees failures that left nothing in their
run directory (a refused directory holding another experiment) as well as the others. Each
sweep command has its own folder of records (the driver names it in $COEVOLVE_SWEEP_COMMAND,
which its jobs inherit), so two commands on one directory each report their own jobs.
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from coevolve import provenance, rundir, stopping

log = logging.getLogger("coevolve")

COMMAND_ENV = "COEVOLVE_SWEEP_COMMAND"  # the sweep command a job belongs to
# A sweep's exit code: 0 when every job is done (ran, resumed, extended or already finished),
# EXIT_FAILED when a job failed, else EXIT_ELSEWHERE when another process is running one of
# its runs (that process reports it), 128 + n when signal n stopped it.
EXIT_FAILED, EXIT_ELSEWHERE = 1, 3
# the job-record folders this process's sweep commands hold to their end (a module's, not the
# callback's: submitit pickles the callbacks with the launcher, and an open file does not pickle)
_HELD: list[Any] = []
OUTCOMES = ("ran", "resumed", "extended", "already finished", "being run elsewhere", "failed")


def _jobs(sweep_dir: Path, command: str | None) -> list[dict[str, Any]]:
    """This sweep command's job records; one that cannot be read is said, not skipped."""
    jobs, unreadable = rundir.read_jobs(sweep_dir, command)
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
    if record["status"] in ("failed", "already finished", "being run elsewhere"):
        return record["status"]
    return {"new": "ran", "resumed": "resumed", "extended": "extended"}.get(
        record.get("started_as"), "ran")


def _counted(counts: dict[str, int]) -> str:
    return ", ".join(f"{counts[k]} {k}" for k in OUTCOMES if counts[k])


def summarise(sweep_dir: Path, jobs: list[dict[str, Any]] | None = None,
              complete: bool = True) -> tuple[str, int]:
    """(a readable summary, the exit code it calls for: see EXIT_FAILED).

    `jobs`: this sweep command's job records (None: only the runs under the directory, the exit
    code then EXIT_FAILED if one failed); `complete`: whether the command reached its end.
    """
    sweep_dir = Path(sweep_dir)
    lines: list[str] = []
    counts = {k: 0 for k in OUTCOMES}
    for j in jobs or []:
        counts[_job_outcome(j)] += 1
    requeues = sum(int(j.get("requeues") or 0) for j in jobs or [])
    if jobs is not None:
        head = f"sweep {sweep_dir}: {len(jobs)} jobs: {_counted(counts)}"
        if jobs and counts["already finished"] == len(jobs):
            head += " (nothing to do)"
        if not complete:
            stopped = stopping.stopped_by()
            head = (f"sweep {sweep_dir} stopped by {stopped} before all its jobs reported"
                    if stopped else f"sweep {sweep_dir} stopped before all its jobs reported "
                    "(see the error above)") + f"; {len(jobs)} jobs reported"
            head += f": {_counted(counts)}" if jobs else ""
        if requeues:
            head += f"; requeued {requeues} time{'s' if requeues > 1 else ''} in all"
        lines.append(head)
        for j in jobs:
            name = _name(j.get("run"), sweep_dir)
            if j["status"] == "failed":
                lines.append(f"  FAILED {name}: {j.get('error')}")
            elif j["status"] == "being run elsewhere":
                lines.append(f"  ELSEWHERE {name}: being run by {j.get('holder')}; not run "
                             "twice (that command reports it)")
            if j.get("requeues"):
                lines.append(f"  REQUEUED {name}: {j['requeues']} time(s) (a time limit or "
                             "pre-emption), resumed from its checkpoint each time")
    runs, failed_runs = _runs_under(sweep_dir, jobs, complete)
    lines += runs
    if jobs is None:
        return "\n".join(lines), EXIT_FAILED if failed_runs else 0
    code = (EXIT_FAILED if counts["failed"] else
            EXIT_ELSEWHERE if counts["being run elsewhere"] else 0)
    return "\n".join(lines), code


def _runs_under(sweep_dir: Path, jobs: list[dict[str, Any]] | None,
                complete: bool) -> tuple[list[str], int]:
    """(the state of every run under the sweep directory, with the failed runs the jobs did not
    name already and the runs a sweep stopped early left unfinished; how many runs failed)."""
    rows, _, warnings = provenance.review([sweep_dir])
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    lines = [f"{'runs under' if jobs is not None else 'sweep'} {sweep_dir}: {len(rows)} runs: "
             + ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))]
    job_failures = {_name(j.get("run"), sweep_dir) for j in jobs or [] if j["status"] == "failed"}
    for r in rows:
        name = _name(r["run"], sweep_dir)
        if r["status"] == "failed" and name not in job_failures:
            lines.append(f"  FAILED {name}: {r['error']}")
        elif r["status"] == "interrupted" and not complete:
            lines.append(f"  INTERRUPTED {name}: {r['stopped']}; the same command continues it")
        elif r["status"] == "running" and not complete:
            lines.append(f"  NOT FINISHED {name}: killed, cancelled, or still running on the "
                         "cluster; run the same command again (once it has stopped) to resume")
    return (lines + [f"  warning: {w}" for w in warnings],
            sum(r["status"] == "failed" for r in rows))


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
        self.command: str | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        refuse_locked_parents(config)
        # every job records the command typed, wherever the launcher runs it (joblib's loky
        # workers and submitit's jobs inherit the environment; their own argv is not it)
        os.environ[provenance.SWEEP_ARGV] = json.dumps(provenance.command())
        self.sweep_dir = Path(config.hydra.sweep.dir)
        # this command's own job records, whatever other command runs on the same directory
        self.command = f"{time.strftime('%Y%m%dT%H%M%S')}-{socket.gethostname()}-{os.getpid()}"
        os.environ[COMMAND_ENV] = self.command  # the jobs' processes inherit it
        _HELD.append(rundir.open_jobs(self.sweep_dir, self.command))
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
                  "holder": value.get("holder"), "requeues": _requeues(),
                  "ended": provenance.now()}
        try:
            rundir.write_job(Path(config.hydra.sweep.dir), record, os.environ.get(COMMAND_ENV))
        except rundir.WriteError as err:  # never stop the sweep: the summary misses this job
            log.error("job %s (%s) %s: %s", record["job"], record["status"], err,
                      record["error"] or "")

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        self.sweep_dir = None
        os.environ.pop(provenance.SWEEP_ARGV, None)  # a later run of this process is not a job
        text, code = summarise(sweep_dir, _jobs(sweep_dir, self.command))
        print(text, flush=True)
        if code:
            sys.exit(code)

    def _stopped_early(self) -> None:
        if self.sweep_dir is None:  # the sweep reached its end and printed its summary
            return
        try:
            text, _ = summarise(self.sweep_dir, _jobs(self.sweep_dir, self.command),
                                complete=False)
        except Exception as err:  # on the way out: never mask the error that stopped the sweep
            text = f"sweep {self.sweep_dir} stopped early (no summary: {err})"
        print(text, file=sys.stderr, flush=True)


def _requeues() -> int:
    """How many times the job system put this job back in its queue (Slurm counts them)."""
    try:
        return int(os.environ.get("SLURM_RESTART_COUNT", 0))
    except ValueError:
        return 0
