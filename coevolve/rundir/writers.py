"""The run directory's writers: every file atomically (temporary copy, fsync, rename), the two
tables row by row, and the run's log file; a write that fails is a `WriteError` naming the file,
never its temporary copy."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coevolve.rundir.names import (
    BEST,
    BEST_BODY,
    CHECKPOINT,
    CONFIG,
    FINAL,
    FINAL_HISTORY,
    GENERATIONS,
    HYDRA_DIR,
    HYDRA_RECORD,
    LOCK,
    LOG,
    OVERRIDES,
    PREVIOUS_CHECKPOINT,
    PROVENANCE,
    VARIATION,
    WriteError,
    milestone_dir,
)

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turn an OSError while writing `path` into a WriteError naming it (not its temp file)."""
    try:
        yield
    except WriteError:
        raise
    except OSError as err:
        raise WriteError(path, err) from err


def _temp_copy(path: Path, raw: bytes) -> str:
    """`raw` in a new, fsynced temporary file beside `path`; returns its name."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-")
    with _removed_on_failure(tmp):
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide results from colleagues
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
    return tmp


@contextlib.contextmanager
def _removed_on_failure(tmp: str | Path) -> Iterator[None]:
    """A temporary file that must not outlive a failed write (a full disk, a kill)."""
    try:
        yield
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write to a temporary file beside `path`, fsync, then rename over it: a reader (or a
    resumed run) never sees half a file, whenever a run dies or the disk fills."""
    path = Path(path)
    with writing(path):
        tmp = _temp_copy(path, data.encode() if isinstance(data, str) else data)
        with _removed_on_failure(tmp):
            os.replace(tmp, path)


def write_json(path: Path, obj: Any) -> None:
    atomic_write(path, json.dumps(obj, indent=2) + "\n")


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # no pickle: plain arrays only
    return buffer.getvalue()


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Arrays to .npz (no pickle), atomically."""
    atomic_write(path, _npz_bytes(arrays))


def append_row(path: Path, line: str) -> None:
    """One CSV row, flushed at once (a killed run leaves at most its last line cut)."""
    with writing(path), open(path, "a") as f:
        f.write(line + "\n")
        f.flush()


def write_provenance(run_dir: Path, prov: dict[str, Any]) -> None:
    write_json(Path(run_dir) / PROVENANCE, prov)


@dataclass(frozen=True)
class HydraRecord:
    """The texts of Hydra's record of a run (.hydra/): the task config, the overrides, and
    Hydra's own config (None: leave hydra.yaml as it is)."""

    config: str
    overrides: str
    hydra: str | None = None


def write_hydra_record(run_dir: Path, record: HydraRecord) -> None:
    """Hydra's record of the run, written by the run layer once it knows the directory is this
    run's (Hydra's own writing is off: hydra.output_subdir=null), so a directory that is refused
    or already finished is left exactly as it was."""
    hydra_dir = Path(run_dir) / HYDRA_DIR
    with writing(hydra_dir):
        hydra_dir.mkdir(exist_ok=True)
    atomic_write(Path(run_dir) / CONFIG, record.config)
    atomic_write(Path(run_dir) / OVERRIDES, record.overrides)
    if record.hydra is not None:
        atomic_write(Path(run_dir) / HYDRA_RECORD, record.hydra)


def write_checkpoint(run_dir: Path, arrays: dict[str, np.ndarray]) -> None:
    """The new checkpoint, keeping the one before as PREVIOUS_CHECKPOINT: a checkpoint damaged
    after it was written (a truncated copy, a bad disk) costs a few generations, not the run.
    CHECKPOINT itself is always there once written: the one before becomes PREVIOUS_CHECKPOINT
    through a hard link (a copy where links are not supported), then the new one is renamed
    over it."""
    run_dir = Path(run_dir)
    path, previous = run_dir / CHECKPOINT, run_dir / PREVIOUS_CHECKPOINT
    with writing(path):
        tmp = _temp_copy(path, _npz_bytes(arrays))
        with _removed_on_failure(tmp):
            if path.exists():
                _keep_as(path, previous)
            os.replace(tmp, path)


def _keep_as(path: Path, keep: Path) -> None:
    """`keep` becomes what `path` holds now (atomically), `path` untouched."""
    link = keep.with_name(f".{keep.name}-{os.getpid()}")
    with contextlib.suppress(FileNotFoundError):
        os.remove(link)
    try:
        os.link(path, link)
    except OSError:  # a filesystem without hard links
        link = Path(_temp_copy(keep, path.read_bytes()))
    with _removed_on_failure(link):
        os.replace(link, keep)


def keep_milestone_best(run_dir: Path, budget: float) -> None:
    """Before an extension replaces them: copy best.npz and best_body.json, the best individual
    of the budget just finished, into `milestone_dir` (never overwriting a kept copy, so a kill
    and a repeat keep the first)."""
    target = milestone_dir(run_dir, budget)
    for name in (BEST, BEST_BODY):
        source = Path(run_dir) / name
        if source.exists() and not (target / name).exists():
            with writing(target):
                target.mkdir(parents=True, exist_ok=True)
            atomic_write(target / name, source.read_bytes())


def unwritable(path: Path) -> Path | None:
    """The first of `path` (or, if it does not exist yet, its nearest existing ancestor) and
    the run-directory files in it that this process cannot write; None when all are writable."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    if not os.access(path, os.W_OK):
        return path
    if path.is_dir():
        names = (PROVENANCE, GENERATIONS, VARIATION, BEST, BEST_BODY, FINAL, FINAL_HISTORY,
                 CHECKPOINT, PREVIOUS_CHECKPOINT, LOG, LOCK, HYDRA_DIR, CONFIG, OVERRIDES,
                 HYDRA_RECORD)
        for name in names:
            if (path / name).exists() and not os.access(path / name, os.W_OK):
                return path / name
    return None


def unwritable_message(path: Path, what: Path) -> str:
    """One line for a run (or sweep) directory that cannot be written."""
    where = "" if Path(what).absolute() == Path(path).absolute() else f" ({what})"
    return (f"{path}: cannot be written{where}: read-only, immutable or without write "
            "permission; make it writable (chmod u+w, or chattr -i if immutable) or choose "
            "another directory (hydra.run.dir=... or hydra.sweep.dir=...)")


class _JobLogHandler(logging.FileHandler):
    """coevolve.log: a log line that cannot be written (disk full) is dropped with one warning on
    stderr, not a traceback per line that would bury the run's own error."""

    warned = False

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 - logging's name
        if not self.warned:
            self.warned = True
            print(f"coevolve: cannot write {self.baseFilename}; its log lines go to the console "
                  "only", file=sys.stderr)


@contextlib.contextmanager
def job_log(run_dir: Path) -> Iterator[None]:
    """The run's log file (LOG), attached to the root logger while the run is written: opened
    only once the run layer knows the directory is this run's, formatted as the console."""
    root = logging.getLogger()
    path = (Path(run_dir) / LOG).absolute()
    if any(getattr(h, "baseFilename", None) == str(path) for h in root.handlers):
        yield  # Hydra's own file handler writes it (a run repeated from its saved config)
        return
    handler = _JobLogHandler(path)
    handler.setFormatter(next((h.formatter for h in root.handlers if h.formatter), None)
                         or logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - "
                                              "%(message)s"))
    root.addHandler(handler)
    try:
        yield
    finally:
        root.removeHandler(handler)
        handler.close()


__all__ = ["HydraRecord", "append_row", "atomic_write", "job_log", "keep_milestone_best",
           "unwritable", "unwritable_message", "write_checkpoint", "write_hydra_record",
           "write_json", "write_npz", "write_provenance", "writing"]
