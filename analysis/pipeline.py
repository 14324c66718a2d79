"""Sweep directories → Context (statistics) → figures → report: the whole analysis in one call."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from coevolve import rundir

# bodies, per_seed and power register their figures (5 and 7, per-seed curves, seeds) on import
from . import bodies, per_seed, power, stats  # noqa: F401
from . import grid as grid_mod
from .context import Context, FigureResult, Options
from .display import ordered_conditions
from .load import Dataset, load, select


class NoRuns(LookupError):
    """Nothing to analyse: the directories hold no run."""


class BadComparison(ValueError):
    """`--compare` names a condition no run has."""


def check_comparisons(runs: pd.DataFrame, chosen: Iterable[tuple[str, str]] | None) -> None:
    """Refuse a chosen comparison that names a condition of no run found, in one line."""
    if chosen is None:
        return
    known = ordered_conditions(runs["condition"])
    for pair in chosen:
        for condition in pair:
            if condition not in known:
                raise BadComparison(
                    f"--compare {':'.join(pair)}: no run has condition {condition!r} (the runs' "
                    f"conditions: {', '.join(known) or 'none'})")


def grids_for(runs: pd.DataFrame, options: Options) -> dict[str, np.ndarray]:
    """One grid per robot, ending at the robot's budget (largest `budget.steps` among its runs).

    All conditions of a robot share it, so their curves are compared point by point. Without a
    recorded budget the grid ends at the furthest step any run of the robot reached.
    """
    grids = {}
    for robot, g in runs.groupby("robot"):
        end = g["budget_steps"].max()
        if not np.isfinite(end) or end <= 0:
            end = g["last_steps"].max()
        if np.isfinite(end) and end > 0:
            grids[str(robot)] = grid_mod.make_grid(
                float(end), options.grid_points, options.grid_step
            )
    return grids


def compute(data: Dataset, options: Options | None = None) -> Context:
    """All statistics of the selected runs (no files written)."""
    options = options or Options()
    check_comparisons(data.runs, options.compare)
    t0 = time.perf_counter()
    sel = select(data, options.include_unfinished, options.seeds)
    ids = set(sel.included["run_id"])
    grids = grids_for(sel.included, options)

    gens = data.generations[data.generations["run_id"].isin(ids)]
    aligned = grid_mod.align(gens, grids, "best_post_eval")
    curves = stats.curve_stats(
        aligned, grids, n_resamples=options.curve_resamples, seed=options.seed,
        confidence=options.confidence,
    )

    var = data.variation[data.variation["run_id"].isin(ids)]
    parts = []
    for kind in ("control", "body"):
        col = f"{kind}_variation"
        if col not in var.columns:
            continue
        a = grid_mod.align(var, grids, col, how="bin_mean")
        if kind == "body":  # body genes never change outside co-evolution: nothing to plot
            a = a[a["condition"] == "coevolving"]
        c = stats.curve_stats(
            a, grids, n_resamples=options.curve_resamples, seed=options.seed,
            confidence=options.confidence, purpose=f"variation-{kind}",
        )
        if len(c):  # an empty part would turn every column of the concatenation to object
            parts.append(c.assign(kind=kind))
    variation_curves = (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=[*curves.columns, "kind"])
    )
    t1 = time.perf_counter()

    final = stats.final_values(sel.included)
    groups = stats.summarise_groups(
        final, n_resamples=options.resamples, seed=options.seed, confidence=options.confidence
    )
    comparisons = stats.compare_groups(
        final, alpha=options.alpha, chosen=options.compare, n_resamples=options.resamples,
        seed=options.seed, confidence=options.confidence)
    t2 = time.perf_counter()
    return Context(
        data=data, selection=sel, options=options, grids=grids, curves=curves,
        variation_curves=variation_curves, final=final, groups=groups, comparisons=comparisons,
        not_compared=stats.comparisons_not_made(final, options.compare),
        timings={"curves_seconds": t1 - t0, "final_stats_seconds": t2 - t1},
    )


def draw_figures(ctx: Context, out: Path) -> list[FigureResult]:
    """Run every registered figure generator (one may give several figures, e.g. one per
    robot and condition); a generator that crashes is reported, not fatal."""
    from .figures import FIGURES

    results: list[FigureResult] = []
    for fn in FIGURES:
        try:
            made = fn(ctx, out)
        except Exception as exc:  # noqa: BLE001 - one broken figure must not lose the report
            name = getattr(fn, "__name__", repr(fn))
            print(f"analysis: figure generator {name} failed: {exc!r}", file=sys.stderr)
            made = FigureResult(key=name, title=name, missing=f"generator failed: {exc!r}")
        results += made if isinstance(made, list) else [made]
    return results


def analyse(
    dirs: rundir.Dirs, out: str | Path = "figures", options: Options | None = None
) -> tuple[Context, list[FigureResult], Path]:
    """Load `dirs`, compute everything, write figures, tables and `report.md` into `out`."""
    from .report import write_report

    options = options or Options()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = load(dirs, options.budget)
    if data.runs.empty:
        raise NoRuns("no runs under " + ", ".join(str(d) for d in data.sources)
                     + " (no run directory holds provenance.json or generations.csv)")
    t1 = time.perf_counter()
    ctx = compute(data, options)
    t2 = time.perf_counter()
    figures = draw_figures(ctx, out)
    t3 = time.perf_counter()
    report = write_report(ctx, figures, out)
    t4 = time.perf_counter()
    ctx.timings.update(
        load_seconds=t1 - t0, stats_seconds=t2 - t1, figures_seconds=t3 - t2,
        report_seconds=t4 - t3, total_seconds=t4 - t0,
    )
    return ctx, figures, report
