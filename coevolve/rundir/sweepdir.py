"""A sweep directory's own records, and finding the runs in it: which directories under a path
are run directories, which cannot be written, what each job of a sweep command did
(.jobs/<command>/), and the latest command's overrides (Hydra's multirun.yaml)."""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from coevolve.rundir.names import (
    DEFAULT_SUBDIR,
    GENERATIONS,
    JOBS,
    LOCK,
    PROVENANCE,
    SWEEP_RECORD,
    RunDirError,
)
from coevolve.rundir.readers import read_json, read_yaml
from coevolve.rundir.writers import write_json, writing

Dirs = str | os.PathLike[str] | Iterable[str | os.PathLike[str]]


def as_dirs(dirs: Dirs) -> list[Path]:
    """`dirs` as a list of paths, whether it is one directory (a str or Path) or several."""
    if isinstance(dirs, str | os.PathLike):
        return [Path(dirs)]
    return [Path(d) for d in dirs]


def _walk(top: Path) -> Iterable[tuple[Path, list[str]]]:
    """(directory, its file names) for `top` and every directory under it, but for hidden ones
    (.hydra, .jobs) and a run directory's own subdirectories."""
    if not top.is_dir():
        raise FileNotFoundError(f"{top} does not exist or is not a directory")
    for root, subdirs, files in os.walk(top):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
        if GENERATIONS in files or PROVENANCE in files:
            subdirs[:] = []
        yield Path(root), files


def find_runs(dirs: Dirs) -> list[Path]:
    """Every run directory under `dirs` (one directory or several: `as_dirs`) holding
    generations.csv or provenance.json, once.

    Recursive, because sweeps nest (`<sweep>/<robot>/<condition>/seed_<n>`) and single runs
    don't."""
    seen: set[Path] = set()
    found: list[Path] = []
    for top in as_dirs(dirs):
        for root, files in _walk(top):
            if (GENERATIONS in files or PROVENANCE in files) and root.resolve() not in seen:
                seen.add(root.resolve())
                found.append(root)
    return found


def find_sweeps(top: Path) -> list[Path]:
    """Every sweep directory under `top`, itself included: those holding Hydra's multirun.yaml
    (a study's folder may hold several sweeps, e.g. results/study and results/decay/l2)."""
    return [root for root, files in _walk(Path(top)) if SWEEP_RECORD in files]


def locked_dirs(top: Path) -> list[Path]:
    """The directories under `top` (itself included) that are not run directories and that
    this process cannot write: a new run directory could not be made in them."""
    if not Path(top).is_dir():
        return []
    locked = []
    for root, subdirs, files in os.walk(top):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
        if GENERATIONS in files or PROVENANCE in files:
            subdirs[:] = []  # a run directory: the run layer says when it cannot be written
        elif not os.access(root, os.W_OK):
            locked.append(Path(root))
    return locked


def _jobs_dir(sweep_dir: Path, command: str | None) -> Path:
    return Path(sweep_dir) / JOBS / command if command else Path(sweep_dir) / JOBS


def open_jobs(sweep_dir: Path, command: str) -> IO[str]:
    """The folder of one sweep command's job records, .jobs/<command>/, held (its .lock) for as
    long as the returned file is open: the command's driver keeps it open to its end. The
    records of the commands that are over (nobody holds their folder) are removed, never a
    running command's, so two sweeps on one directory never mix or clear each other's."""
    jobs = Path(sweep_dir) / JOBS
    mine = _jobs_dir(sweep_dir, command)
    with writing(mine):
        mine.mkdir(parents=True, exist_ok=True)
        held = open(mine / LOCK, "a")  # noqa: SIM115 - open for as long as the command runs
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
    for old in jobs.glob("*.json"):  # records of coevolve before one folder per command
        old.unlink(missing_ok=True)
    for other in jobs.iterdir():
        if other != mine and other.is_dir() and not _held(other / LOCK):
            shutil.rmtree(other, ignore_errors=True)
    return held


def _held(path: Path) -> bool:
    try:
        with open(path) as f:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:  # no lock file (an older layout) or unreadable: over
        return False
    return False


def write_job(sweep_dir: Path, record: dict[str, Any], command: str | None) -> None:
    """What one job of a sweep command did, in .jobs/<command>/<job number>.json (None: a job
    that does not know its command, in .jobs/)."""
    jobs = _jobs_dir(sweep_dir, command)
    with writing(jobs):
        jobs.mkdir(parents=True, exist_ok=True)
    write_json(jobs / f"{record['job']}.json", record)


def read_sweep_task(sweep_dir: Path) -> tuple[list[str], str] | None:
    """(the task overrides, the job subdirectory pattern) of the latest sweep command over
    `sweep_dir`, from Hydra's multirun.yaml (None when it is not a sweep directory)."""
    path = Path(sweep_dir) / SWEEP_RECORD
    record = read_yaml(path, "it is rewritten by the next sweep command")
    if record is None:
        return None
    hydra = (record.get("hydra") or {}) if isinstance(record, dict) else {}
    task = (hydra.get("overrides") or {}).get("task")
    if not isinstance(task, list):
        return None
    return [str(t) for t in task], str((hydra.get("sweep") or {}).get("subdir")
                                       or DEFAULT_SUBDIR)


def read_jobs(sweep_dir: Path, command: str | None) -> tuple[list[dict[str, Any]], list[str]]:
    """(the job records of one sweep command over `sweep_dir`, in job order; the records that
    could not be read, each as one line)."""
    records, problems = [], []
    for path in sorted(_jobs_dir(sweep_dir, command).glob("*.json")):
        try:
            record = read_json(path, "it is rewritten by the next sweep command")
        except RunDirError as err:
            problems.append(str(err))
            continue
        if isinstance(record, dict):
            records.append(record)
    return sorted(records, key=lambda r: r.get("job", 0)), problems


__all__ = ["Dirs", "as_dirs", "find_runs", "find_sweeps", "locked_dirs", "open_jobs", "read_jobs",
           "read_sweep_task", "write_job"]
