"""The run directory (docs/run-directory.md) in code: its file names, the atomic writers and the
validating readers.

Every part that writes or reads a run directory goes through here: the engine's checkpoint, the
recorder (coevolve.records), the runner, provenance review, the sweep summary, rendering and
`analysis/`. A reader returns data that satisfies the contract, or raises `RunDirError`, whose
message is one line: the file, what is wrong with it, and what to do. So a damaged file is
diagnosed once, the same way, for every reader.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import logging
import math
import os
import re
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TypeVar

import numpy as np

log = logging.getLogger("coevolve")

# ------------------------------------------------------------------------------------ names
HYDRA_DIR = ".hydra"
CONFIG = f"{HYDRA_DIR}/config.yaml"
HYDRA_RECORD = f"{HYDRA_DIR}/hydra.yaml"
OVERRIDES = f"{HYDRA_DIR}/overrides.yaml"
PROVENANCE = "provenance.json"
GENERATIONS = "generations.csv"
VARIATION = "variation.csv"
BEST = "best.npz"
BEST_BODY = "best_body.json"
FINAL = "final.json"
FINAL_HISTORY = "final_history.json"
MILESTONES = "milestones"  # milestones/<budget>/: the best individual of each budget extended past
CHECKPOINT = "checkpoint.npz"
PREVIOUS_CHECKPOINT = "checkpoint.previous.npz"  # the fallback if CHECKPOINT is damaged
LOG = "coevolve.log"
LOCK = ".lock"
TRACKING = "mlflow.json"  # with logger=mlflow: the MLflow run this run continues
JOBS = ".jobs"  # in a sweep directory: .jobs/<command>/<job number>.json, per sweep command
SWEEP_RECORD = "multirun.yaml"  # in a sweep directory: Hydra's record of the latest command
DEFAULT_SUBDIR = "${robot.name}/${condition.name}/seed_${seed}"
# provenance.json's status: interrupted is a stop signal's end (its last entry of
# `interruptions` says which and where), which the same command continues
RUN_STATES = ("running", "finished", "failed", "interrupted")

GENERATION_COLUMNS = (
    "generation", "steps", "fitness_best", "fitness_mean", "fitness_centroid", "post_eval",
    "best_post_eval", "post_eval_source", "episodes", "episode_steps_mean", "weight_size",
    "body_gene_abs_mean", "wall_time", "steps_per_second",
)
WALL_CLOCK_COLUMNS = ("wall_time", "steps_per_second")
VARIATION_COLUMNS = ("steps", "control_variation", "body_variation",
                     "control_variation_centroid", "body_variation_centroid")
TEXT_COLUMNS = ("post_eval_source",)  # every other known column holds finite numbers
BEST_KEYS = ("brain", "body_genes", "norm_mean", "norm_std", "generation", "post_eval")

FRESH_START = ("move the directory away (or choose another: hydra.run.dir=... or "
               "hydra.sweep.dir=...) to compute the run afresh")


class RunDirError(ValueError):
    """A run-directory file that breaks the contract. One line: file, problem, way out."""

    def __init__(self, path: Path | str, problem: str, way_out: str | None = None) -> None:
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}" + (f"; {way_out}" if way_out else ""))


class WriteError(OSError):
    """A run-directory file that could not be written (disk full, read-only, immutable)."""

    def __init__(self, path: Path, err: OSError) -> None:
        super().__init__(err.errno, f"could not write {path}: {err.strerror or err}")
        self.path = path

    def __str__(self) -> str:  # without OSError's "[Errno 28]" prefix
        return str(self.strerror)


# ----------------------------------------------------------------------------------- writers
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
            import sys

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


# ----------------------------------------------------------------------------------- readers
def _read_text(path: Path, way_out: str) -> str | None:
    """A file's text, or None when it does not exist."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        raise RunDirError(path, f"unreadable ({err})", way_out) from None


def read_json(path: Path, way_out: str = FRESH_START) -> Any | None:
    """A JSON file of the contract, or None when it does not exist."""
    text = _read_text(path, way_out)
    if text is None:
        return None
    try:
        return json.loads(text)
    except ValueError as err:
        raise RunDirError(path, f"not valid JSON ({err})", way_out) from None


def _object(path: Path, data: Any, way_out: str) -> dict[str, Any] | None:
    if data is not None and not isinstance(data, dict):
        raise RunDirError(path, f"holds a {type(data).__name__}, not an object", way_out)
    return data


def read_provenance(run_dir: Path) -> dict[str, Any] | None:
    """provenance.json (None when absent)."""
    path = Path(run_dir) / PROVENANCE
    way_out = ("it is the run's record: restore it from a copy, or " + FRESH_START)
    prov = _object(path, read_json(path, way_out), way_out)
    if prov is not None and prov.get("status") not in RUN_STATES:
        raise RunDirError(path, f"status {prov.get('status')!r} is not one of "
                          + ", ".join(RUN_STATES), way_out)
    return prov


def read_config(run_dir: Path) -> dict[str, Any] | None:
    """.hydra/config.yaml as plain values, interpolations resolved where they can be (None when
    absent)."""
    import yaml

    path = Path(run_dir) / CONFIG
    way_out = ("restore it (provenance.json holds the run's config; an unfinished run's own "
               "command rewrites it when it resumes)")
    text = _read_text(path, way_out)
    if text is None:
        return None
    try:
        cfg = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise RunDirError(path, f"unreadable YAML ({first})", way_out) from None
    if not isinstance(cfg, dict):
        raise RunDirError(path, f"holds a {type(cfg).__name__}, not a config", way_out)
    if "${" in text:  # Hydra may store interpolations; resolve what can be resolved
        from omegaconf import OmegaConf

        with contextlib.suppress(Exception):  # e.g. ${hydra:...}: keep the raw text
            cfg = OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)
    return cfg


def run_config(run_dir: Path) -> dict[str, Any] | None:
    """The run's resolved config: provenance.json's copy, else .hydra/config.yaml."""
    prov = read_provenance(run_dir)
    if prov is not None and prov.get("config"):
        return prov["config"]
    return read_config(run_dir)


def _finite(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def read_final(run_dir: Path) -> dict[str, Any] | None:
    """final.json (None when absent): its mean, std and returns are finite numbers."""
    path = Path(run_dir) / FINAL
    way_out = ("delete it and run the same command again to re-test the best individual "
               "(or leave the run out)")
    final = _object(path, read_json(path, way_out), way_out)
    if final is None:
        return None
    returns = final.get("returns")
    if not isinstance(returns, list):
        raise RunDirError(path, "has no list of returns", way_out)
    for key in ("mean", "std"):
        if not _finite(final.get(key)):
            raise RunDirError(path, f"{key} is {final.get(key)!r}, not a finite number", way_out)
    bad = [r for r in returns if not _finite(r)]
    if bad:
        raise RunDirError(path, f"{len(bad)} of its {len(returns)} returns are not finite "
                          f"numbers ({bad[0]!r})", way_out)
    return final


def read_final_history(run_dir: Path) -> list[dict[str, Any]]:
    """final_history.json: the re-tests at earlier budgets, oldest first ([] when absent)."""
    path = Path(run_dir) / FINAL_HISTORY
    history = read_json(path)
    if history is None:
        return []
    if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
        raise RunDirError(path, "is not a list of final.json records", FRESH_START)
    return history


def _npz_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of an .npz, read in full (a truncated member fails here, not later)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: np.array(z[k]) for k in z.files}


_NPZ_ERRORS = (OSError, ValueError, EOFError, KeyError, IndexError, TypeError, RuntimeError,
               zipfile.BadZipFile, zipfile.LargeZipFile)


def _why(err: BaseException) -> str:
    """An exception in a few words: its type and the first sentence of its message."""
    first = str(err).split(". ")[0].splitlines()[0] if str(err) else ""
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


def read_best(run_dir: Path) -> dict[str, np.ndarray] | None:
    """best.npz's arrays (None when absent)."""
    path = Path(run_dir) / BEST
    if not path.exists():
        return None
    way_out = ("run the same command again: a resumed run rewrites it from its checkpoint "
               "(a finished one: restore it from a copy)")
    try:
        arrays = _npz_arrays(path)
    except _NPZ_ERRORS as err:
        raise RunDirError(path, f"damaged ({_why(err)})", way_out) from None
    missing = [k for k in BEST_KEYS if k not in arrays]
    if missing:
        raise RunDirError(path, f"has no {', '.join(missing)}", way_out)
    return arrays


def read_best_body(run_dir: Path) -> dict[str, Any] | None:
    """best_body.json (None when absent)."""
    path = Path(run_dir) / BEST_BODY
    return _object(path, read_json(path), FRESH_START)


# ------------------------------------------------------------------------------- milestones
def milestone_dir(run_dir: Path, budget: float) -> Path:
    """Where a run extended past `budget` keeps that budget's best.npz and best_body.json."""
    return Path(run_dir) / MILESTONES / str(int(budget))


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


def final_at(run_dir: Path, budget: float) -> dict[str, Any] | None:
    """The re-test a run made when it finished `budget` (final.json, or the entry of
    final_history.json once it has been extended), or None."""
    final = read_final(run_dir)
    done = [f for f in [*read_final_history(run_dir), *([final] if final else [])]
            if f.get("budget_steps") == budget]
    return done[-1] if done else None


def best_dir_at(run_dir: Path, budget: float) -> Path | None:
    """The directory whose best.npz and best_body.json are the best individual as of `budget`:
    the run's own while final.json is that budget's, else the kept milestone copy (None when
    the run was extended before copies were kept)."""
    final = read_final(run_dir)
    if final is not None and final.get("budget_steps") == budget:
        return Path(run_dir)
    kept = milestone_dir(run_dir, budget)
    return kept if (kept / BEST).exists() else None


T = TypeVar("T")


def has_checkpoint(run_dir: Path) -> bool:
    return any((Path(run_dir) / n).exists() for n in (CHECKPOINT, PREVIOUS_CHECKPOINT))


def read_checkpoint(run_dir: Path, restore: Callable[[dict[str, np.ndarray]], T]) -> T | None:
    """`restore` of the newest checkpoint that loads (None when there is none): a damaged
    CHECKPOINT falls back, with a warning, to PREVIOUS_CHECKPOINT; a resume from it recomputes
    the generations in between to the same rows."""
    run_dir = Path(run_dir)
    damaged: list[str] = []
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        path = run_dir / name
        if not path.exists():
            continue
        try:
            state = restore(_npz_arrays(path))
        except _NPZ_ERRORS as err:
            damaged.append(f"{name} is damaged ({_why(err)})")
            continue
        if damaged:
            log.warning("%s: %s; resuming from %s (the generations since are computed again, "
                        "to the same results)", run_dir, damaged[0], name)
        return state
    if not damaged:
        return None
    raise RunDirError(run_dir, "no checkpoint to resume from: " + "; ".join(damaged),
                      f"restore {CHECKPOINT} from a copy, or delete {CHECKPOINT} and "
                      f"{PREVIOUS_CHECKPOINT} to compute the run again from its first "
                      "generation in this directory (to the same results)")


# ------------------------------------------------------------------------------------ tables
@dataclass(frozen=True)
class Table:
    """A CSV of the contract as read: its header, its complete lines (raw text), and whether the
    last line was cut mid-write (a run killed while appending; not yet a row)."""

    path: Path
    header: tuple[str, ...]
    lines: tuple[str, ...]
    cut: bool

    def frame(self):
        """The rows as a DataFrame, every known numeric column checked to be finite numbers."""
        import pandas as pd

        text = "\n".join([",".join(self.header), *self.lines]) + "\n"
        dtype = {c: str for c in self.header if c not in _NUMERIC}
        df = pd.read_csv(io.StringIO(text), index_col=False, dtype=dtype, keep_default_na=False)
        for col in [c for c in self.header if c in _NUMERIC]:
            values = pd.to_numeric(df[col], errors="coerce")
            bad = ~np.isfinite(values.to_numpy(dtype=float))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise RunDirError(self.path, f"line {i + 2}: {col} is {df[col].iloc[i]!r}, not a "
                                  "finite number", _TABLE_WAY_OUT)
            df[col] = values
        return df


_NUMERIC = frozenset(GENERATION_COLUMNS + VARIATION_COLUMNS) - frozenset(TEXT_COLUMNS)
_TABLE_WAY_OUT = ("restore it from a copy, or " + FRESH_START)


def read_table(path: Path, required: Iterable[str] = ()) -> Table | None:
    """A CSV of the contract (None when absent): a header naming `required`, then rows with as
    many fields as the header. A malformed row is an error naming its line, never dropped or
    shifted; only a cut last line (no newline yet) is left out, as not yet written."""
    path = Path(path)
    text = _read_text(path, _TABLE_WAY_OUT)
    if text is None:
        return None
    lines = text.split("\n")
    cut = lines[-1] != ""
    lines = lines[:-1]  # the cut line, or the empty string after the last newline
    if not lines or not lines[0]:
        raise RunDirError(path, "has no header line", _TABLE_WAY_OUT)
    header = tuple(lines[0].split(","))
    missing = [c for c in required if c not in header]
    if missing:
        raise RunDirError(path, f"has no column {', '.join(missing)}", _TABLE_WAY_OUT)
    for i, line in enumerate(lines[1:], start=2):
        n = line.count(",") + 1
        if n != len(header):
            raise RunDirError(path, f"line {i} has {n} fields, its header {len(header)}",
                              _TABLE_WAY_OUT)
    return Table(path, header, tuple(lines[1:]), cut)


def read_generations(run_dir: Path):
    """generations.csv as a DataFrame (None when absent), generations numbered 1, 2, ... with
    steps increasing."""
    table = read_table(Path(run_dir) / GENERATIONS, ("generation", "steps"))
    if table is None:
        return None
    df = table.frame()
    _check_sequence(table.path, df["generation"].to_numpy(), "generation", consecutive=True)
    _check_sequence(table.path, df["steps"].to_numpy(), "steps", consecutive=False)
    return df


def read_variation(run_dir: Path):
    """variation.csv as a DataFrame (None when absent), steps increasing."""
    table = read_table(Path(run_dir) / VARIATION, ("steps",))
    if table is None:
        return None
    df = table.frame()
    _check_sequence(table.path, df["steps"].to_numpy(), "steps", consecutive=False)
    return df


def _check_sequence(path: Path, values: np.ndarray, column: str, consecutive: bool) -> None:
    if not len(values):
        return
    if consecutive:
        bad = np.flatnonzero(values != np.arange(1, len(values) + 1))
        what = "is not the row's number (1, 2, ...)"
    else:
        bad = np.flatnonzero(np.diff(values) <= 0) + 1
        what = "does not increase"
    if len(bad):
        i = int(bad[0])
        raise RunDirError(path, f"line {i + 2}: {column} {values[i]:g} {what}", _TABLE_WAY_OUT)


def steps_done(run_dir: Path) -> list[int]:
    """The cumulative steps of every generations.csv row ([] when it does not exist)."""
    df = read_generations(run_dir)
    return [] if df is None else [int(s) for s in df["steps"]]


def keep_rows(path: Path, columns: tuple[str, ...], keep: Callable[[dict[str, float]], bool],
              needed: int = 0) -> None:
    """Before a resumed run appends again: keep the rows `keep` accepts, which must be at least
    the first `needed` rows (those up to the checkpoint), and drop the rest (and a cut last line).
    A damaged row is an error, never dropped."""
    table = read_table(path)
    if table is None:
        atomic_write(path, ",".join(columns) + "\n")
        return
    df = table.frame()
    kept = [line for line, row in zip(table.lines, df.to_dict("records"), strict=True)
            if keep(row)]
    if len(kept) < needed:
        raise RunDirError(path, f"has {len(kept)} rows up to the checkpoint, which is at row "
                          f"{needed}", _TABLE_WAY_OUT)
    if len(kept) != len(table.lines) or table.cut:
        atomic_write(path, "\n".join([",".join(table.header), *kept]) + "\n")


# ------------------------------------------------------------------------------- identity
SEED_DIR = re.compile(r"seed[_=-]?(\d+)")


def seed_from_path(path: Path) -> int | None:
    m = SEED_DIR.fullmatch(Path(path).name)
    return int(m.group(1)) if m else None


def identity_disagreements(run_dir: Path, config: dict[str, Any] | None,
                           prov: dict[str, Any] | None) -> list[str]:
    """Where the robot, condition or seed of `.hydra/config.yaml`, provenance.json and the
    directory's name (`<robot>/<condition>/seed_<seed>`) disagree."""
    from coevolve.body import ROBOTS

    path = Path(run_dir).absolute()
    said: dict[str, dict[str, Any]] = {"robot": {}, "condition": {}, "seed": {}}
    if config:
        said["robot"][CONFIG] = (config.get("robot") or {}).get("name")
        said["condition"][CONFIG] = (config.get("condition") or {}).get("name")
        said["seed"][CONFIG] = config.get("seed")
    if prov:
        for key in said:
            said[key][PROVENANCE] = prov.get(key)
    seed = seed_from_path(path)
    if seed is not None:
        said["seed"]["its directory name"] = seed
        if path.parent.parent.name in ROBOTS:  # the sweep layout names all three
            said["condition"]["its directory name"] = path.parent.name
            said["robot"]["its directory name"] = path.parent.parent.name
    out = []
    for key, sources in said.items():
        by_value: dict[str, list[str]] = {}
        for where, v in sources.items():
            if v is not None:
                by_value.setdefault(str(v), []).append(where)
        if len(by_value) > 1:
            out.append(f"{key} " + ", ".join(f"{v} in {' and '.join(w)}"
                                             for v, w in by_value.items()))
    return out


# ---------------------------------------------------------------------------------- finding
def find_runs(dirs: Iterable[str | Path]) -> list[Path]:
    """Every run directory under `dirs` (holding generations.csv or provenance.json), once.

    Recursive, because sweeps nest (`<sweep>/<robot>/<condition>/seed_<n>`) and single runs
    don't; hidden directories (.hydra, .jobs) are skipped and a run's own subdirectories are
    not searched."""
    seen: set[Path] = set()
    found: list[Path] = []
    for top in dirs:
        top = Path(top)
        if not top.is_dir():
            raise FileNotFoundError(f"{top} does not exist or is not a directory")
        for root, subdirs, files in os.walk(top):
            subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
            if GENERATIONS in files or PROVENANCE in files:
                resolved = Path(root).resolve()
                if resolved not in seen:
                    seen.add(resolved)
                    found.append(Path(root))
                subdirs[:] = []
    return found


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


# ------------------------------------------------------------------------------ sweep jobs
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
    import yaml

    path = Path(sweep_dir) / SWEEP_RECORD
    way_out = "it is rewritten by the next sweep command"
    text = _read_text(path, way_out)
    if text is None:
        return None
    try:
        record = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)) or {}
    except yaml.YAMLError as err:
        raise RunDirError(path, f"unreadable YAML ({str(err).splitlines()[0]})",
                          way_out) from None
    hydra = record.get("hydra") or {} if isinstance(record, dict) else {}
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
