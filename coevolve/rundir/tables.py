"""The run directory's two tables, generations.csv and variation.csv, as read: every row checked
(as many fields as the header, finite numbers, generations 1, 2, ..., steps increasing), a row
cut mid-write left out, and a resumed run's rows kept back to its checkpoint."""

from __future__ import annotations

import io
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coevolve.rundir.names import (
    FRESH_START,
    GENERATION_COLUMNS,
    GENERATIONS,
    TEXT_COLUMNS,
    VARIATION,
    VARIATION_COLUMNS,
    RunDirError,
)
from coevolve.rundir.readers import read_text
from coevolve.rundir.writers import atomic_write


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
    text = read_text(path, _TABLE_WAY_OUT)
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


__all__ = ["Table", "keep_rows", "read_generations", "read_table", "read_variation",
           "steps_done"]
