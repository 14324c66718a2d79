"""Put runs with different generation counts and step counts on one common step grid.

Runs of one robot end at different step counts and record generations at different steps, so
curves can only be averaged on a shared grid. The rule is carry-forward without invention: a grid
point takes the value of the last generation at or before it; before a run's first generation or
after its last one the point is missing (NaN) and is dropped, never extrapolated.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd


def make_grid(end: float, n_points: int | None = 100, step: float | None = None) -> np.ndarray:
    """Grid points ending at `end`: every `step` steps if given, else `n_points` evenly spaced.

    The grid starts one spacing after 0 (no run has data at step 0) and ends exactly at `end`
    (the budget), so a finished run, whose last generation crosses the budget, covers all of it.
    """
    if not np.isfinite(end) or end <= 0:
        raise ValueError(f"grid end must be a positive number of steps, got {end}")
    if step is not None:
        if step <= 0:
            raise ValueError(f"grid step must be positive, got {step}")
        return np.arange(1, int(np.floor(end / step + 1e-9)) + 1, dtype=float) * step
    if n_points is None or n_points < 1:
        raise ValueError(f"grid needs at least one point, got {n_points}")
    return np.linspace(end / n_points, end, n_points)


def carry_forward(steps: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Value of the last record at or before each grid point; NaN outside [first, last] steps.

    `steps` must be sorted ascending. Rows with a NaN value are ignored, so a missing value is
    never spread, and nothing is returned for a grid point past the run's last recorded step.
    """
    steps = np.asarray(steps, dtype=float)
    values = np.asarray(values, dtype=float)
    grid = np.asarray(grid, dtype=float)
    ok = ~np.isnan(values) & ~np.isnan(steps)
    steps, values = steps[ok], values[ok]
    out = np.full(grid.shape, np.nan)
    if len(steps) == 0:
        return out
    idx = np.searchsorted(steps, grid, side="right") - 1
    inside = (idx >= 0) & (grid <= steps[-1])
    out[inside] = values[idx[inside]]
    return out


def bin_mean(steps: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean of the records in each grid interval (g[i-1], g[i]] (g[-1] = 0).

    For quantities that are not running maxima (the variation records every 1e5 steps), averaging
    within an interval keeps all records instead of sampling one of them. An empty interval
    inside the run's span (grid finer than the records) takes the last record before it, as in
    `carry_forward`; before the first record and past the last one the point is NaN.
    """
    steps = np.asarray(steps, dtype=float)
    values = np.asarray(values, dtype=float)
    grid = np.asarray(grid, dtype=float)
    ok = ~np.isnan(values) & ~np.isnan(steps)
    steps, values = steps[ok], values[ok]
    if len(steps) == 0:
        return np.full(grid.shape, np.nan)
    # bin b holds steps in (grid[b-1], grid[b]]; records past the grid's end fall into no bin
    b = np.searchsorted(grid, steps, side="left")
    inside = b < len(grid)
    sums = np.bincount(b[inside], weights=values[inside], minlength=len(grid))
    counts = np.bincount(b[inside], minlength=len(grid))
    with np.errstate(invalid="ignore", divide="ignore"):
        means = sums / counts
    return np.where(counts > 0, means, carry_forward(steps, values, grid)) * np.where(
        (grid >= steps[0]) & (grid <= steps[-1]), 1.0, np.nan
    )


def align(
    frame: pd.DataFrame,
    grids: Mapping[str, np.ndarray],
    column: str,
    how: str = "carry_forward",
) -> pd.DataFrame:
    """Tidy per-run records → tidy grid values (run_id, robot, condition, seed, steps, value).

    `frame` is a tidy table with `run_id`, `robot`, `condition`, `seed`, `steps` and `column`,
    sorted by steps within each run (as `load` returns it); `grids` gives each robot's grid.
    Missing grid points are dropped, so every returned value was recorded by its run.
    """
    fn = {"carry_forward": carry_forward, "bin_mean": bin_mean}[how]
    out_cols = ["run_id", "robot", "condition", "seed", "steps", "value"]
    if frame.empty or column not in frame.columns:
        return pd.DataFrame(columns=out_cols)
    run_ids = frame["run_id"].to_numpy()
    steps = frame["steps"].to_numpy(dtype=float)
    values = frame[column].to_numpy(dtype=float)
    robots = frame["robot"].to_numpy()
    conditions = frame["condition"].to_numpy()
    seeds = frame["seed"].to_numpy()
    # rows of one run are contiguous in a loaded frame; find each run's slice once
    change = np.flatnonzero(np.diff(run_ids)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(run_ids)]])
    picked: list[tuple[int, np.ndarray, np.ndarray]] = []
    for a, b in zip(starts, ends, strict=True):
        grid = grids.get(robots[a])
        if grid is None:
            continue
        v = fn(steps[a:b], values[a:b], grid)
        keep = ~np.isnan(v)
        if keep.any():
            picked.append((a, grid[keep], v[keep]))
    if not picked:
        return pd.DataFrame(columns=out_cols)
    first = np.repeat([a for a, _, _ in picked], [len(g) for _, g, _ in picked])
    return pd.DataFrame(
        {
            "run_id": run_ids[first],
            "robot": robots[first],
            "condition": conditions[first],
            "seed": seeds[first],
            "steps": np.concatenate([g for _, g, _ in picked]),
            "value": np.concatenate([v for _, _, v in picked]),
        }
    )


def to_matrix(aligned: pd.DataFrame, grid: np.ndarray) -> np.ndarray:
    """Aligned values of one group → array (runs, grid points) with NaN where a run has none."""
    if aligned.empty:
        return np.empty((0, len(grid)))
    ids, rows = np.unique(aligned["run_id"].to_numpy(), return_inverse=True)
    cols = np.searchsorted(grid, aligned["steps"].to_numpy(dtype=float))
    m = np.full((len(ids), len(grid)), np.nan)
    m[rows, cols] = aligned["value"].to_numpy(dtype=float)
    return m
