"""Benchmark of `analysis/`: the paper-scale sweep (240 runs × 2,500 generations) → everything.

Builds 4 robots × 3 conditions × 20 seeds synthetic run directories in a temp dir (not timed as
analysis), then times loading, all statistics and all figures + the report, with the default
options (10,000 bootstrap resamples for the final CIs and per grid point, 100 grid points).
Target: ≤ 60 s.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from analysis.context import Options
from analysis.load import load
from analysis.pipeline import compute, draw_figures
from analysis.report import write_report
from analysis.synthetic import write_sweep

ROBOTS = ("walker", "cheetah", "chain7", "chain13")
CONDITIONS = ("fixed", "coevolving", "pre_evolved")


def run(quick: bool = False) -> dict[str, float]:
    """Time the analysis of a synthetic sweep; `quick` uses 4 seeds × 250 generations."""
    seeds = range(4) if quick else range(20)
    n_generations = 250 if quick else 2_500
    with tempfile.TemporaryDirectory(prefix="analysis-bench-") as tmp:
        root = Path(tmp) / "sweep"
        t0 = time.perf_counter()
        paths = write_sweep(
            root, robots=ROBOTS, conditions=CONDITIONS, seeds=seeds,
            n_generations=n_generations, budget_steps=100_000_000, variation_every=100_000,
        )
        t1 = time.perf_counter()
        data = load([root])
        t2 = time.perf_counter()
        ctx = compute(data, Options())
        t3 = time.perf_counter()
        figures = draw_figures(ctx, Path(tmp) / "out")
        write_report(ctx, figures, Path(tmp) / "out")
        t4 = time.perf_counter()
        drawn = sum(1 for f in figures if not f.missing)
    result = {
        "analysis_seconds": t4 - t1,
        "analysis_load_seconds": t2 - t1,
        "analysis_stats_seconds": t3 - t2,
        "analysis_curve_stats_seconds": ctx.timings["curves_seconds"],
        "analysis_final_stats_seconds": ctx.timings["final_stats_seconds"],
        "analysis_figures_report_seconds": t4 - t3,
        "analysis_synthetic_write_seconds": t1 - t0,
        "analysis_runs": float(len(paths)),
        "analysis_generation_rows": float(len(data.generations)),
        "analysis_figures": float(drawn),
    }
    print(
        f"analysis: {len(paths)} runs × {n_generations} generations "
        f"({len(data.generations):,} rows): {result['analysis_seconds']:.1f} s total "
        f"(load {result['analysis_load_seconds']:.1f} s, statistics "
        f"{result['analysis_stats_seconds']:.1f} s, {drawn} figures + report "
        f"{result['analysis_figures_report_seconds']:.1f} s; target ≤ 60 s); "
        f"writing the synthetic sweep took {result['analysis_synthetic_write_seconds']:.1f} s"
    )
    return result


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
