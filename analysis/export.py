"""A sweep's tables, tidy, for pandas, R or a spreadsheet: one row per run, one per generation.

    python -m analysis.export <sweep dir> [<sweep dir> ...] --out DIR [--format csv|parquet]

writes `runs.<ext>` (one row per run, keyed by `run_id`: robot, condition, seed, status, the
final measures and every config key as a dotted column), `generations.<ext>` and
`variation.<ext>` (long: `run_id` and the run's own columns, nothing repeated from `runs`).
Join them on `run_id` (`generations.merge(runs, on="run_id")`) to get `analysis.load`'s wide
table back. Parquet needs pyarrow (`pip install pyarrow`); CSV needs nothing.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from coevolve import rundir

from .load import KEY_COLUMNS, Dataset, load

FORMATS = ("csv", "parquet")


def tables(data: Dataset) -> dict[str, pd.DataFrame]:
    """`runs` (one row per run), `generations` and `variation` (`run_id` and their own columns:
    the identity and config columns live in `runs` only)."""
    repeated = [*KEY_COLUMNS[1:], *data.config_columns]

    def long(table: pd.DataFrame) -> pd.DataFrame:
        return table.drop(columns=[c for c in repeated if c in table.columns])

    return {"runs": data.runs.reset_index(drop=True), "generations": long(data.generations),
            "variation": long(data.variation)}


def write(data: Dataset, out: Path, fmt: str = "csv") -> list[Path]:
    """Write the tidy tables into `out`; the paths written."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r} is not allowed: it must be one of {', '.join(FORMATS)}")
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ValueError("--format parquet needs pyarrow (pip install pyarrow); or --format csv")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, table in tables(data).items():
        path = out / f"{name}.{fmt}"
        if fmt == "csv":
            table.to_csv(path, index=False)
        else:
            table.to_parquet(path, index=False)
        written.append(path)
    return written


def export(dirs: rundir.Dirs, out: str | Path, fmt: str = "csv") -> list[Path]:
    """Load every run under `dirs` and write its tidy tables into `out`."""
    return write(load(dirs), Path(out), fmt)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.export",
                                description="Write a sweep's tidy tables: runs (one row per "
                                "run, with its config), generations and variation (keyed by "
                                "run_id).")
    p.add_argument("dirs", nargs="+", metavar="SWEEP_DIR",
                   help="directories searched recursively for runs")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--format", default="csv", choices=FORMATS,
                   help="csv (default) or parquet (needs pyarrow)")
    args = p.parse_args(argv)
    data = load(args.dirs)
    if data.runs.empty:
        print(f"analysis.export: no runs found under {', '.join(args.dirs)}", file=sys.stderr)
        return 1
    try:
        written = write(data, Path(args.out), args.format)
    except ValueError as err:
        print(f"analysis.export: {err}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    print(f"analysis.export: {len(data.runs)} runs, {len(data.generations)} generation rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
