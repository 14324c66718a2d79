"""What the figure generators and the report receive: the loaded data and the computed statistics.

Kept apart from `pipeline` so figure generators (including ones other issues add, e.g. the body
panels of Figures 5 and 7) can import it without import cycles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .load import Dataset, Selection


@dataclass(frozen=True)
class Options:
    """Every knob of an analysis; all of it is recorded in the report."""

    include_unfinished: bool = False
    resamples: int = 10_000  # final-performance CIs
    curve_resamples: int = 10_000  # per grid point of the curves (vectorised over the grid)
    seed: int = 0
    grid_points: int = 100
    grid_step: float | None = None
    confidence: float = 0.9
    alpha: float = 0.05
    budget: float | None = None  # a milestone: every run as it stood when it finished this budget
    seeds: tuple[int, ...] | None = None  # only these seeds (None: every seed found)
    #: the comparisons (a, b) of every robot's family; None: the paper's, from the conditions
    #: present (`stats.comparisons_for`)
    compare: tuple[tuple[str, str], ...] | None = None


@dataclass
class Context:
    """Loaded runs and their statistics, ready for figures and the report."""

    data: Dataset
    selection: Selection
    options: Options
    grids: dict[str, np.ndarray]
    curves: pd.DataFrame  # best_post_eval on the grid: robot, condition, steps, n, mean, ci_*
    variation_curves: pd.DataFrame  # same plus `kind` in {"control", "body"}
    final: pd.DataFrame  # tidy final values: run_id, robot, condition, seed, measure, value
    groups: pd.DataFrame  # per-group summary of the final measures
    comparisons: pd.DataFrame  # Mann–Whitney / Bonferroni / A12 table
    not_compared: list[str] = field(default_factory=list)  # families that shrank, and why
    timings: dict[str, float] = field(default_factory=dict)

    def availability(self, robot: str, condition: str, what: str = "curves") -> str | None:
        """None if (robot, condition) has data for `what`, else why not (for the report)."""
        frame = self.curves if what == "curves" else self.variation_curves
        sel = frame[(frame["robot"] == robot) & (frame["condition"] == condition)]
        if len(sel):
            return None
        runs = self.data.runs
        found = runs[(runs["robot"] == robot) & (runs["condition"] == condition)]
        if found.empty:
            return "no runs found"
        inc = self.selection.included
        inc = inc[(inc["robot"] == robot) & (inc["condition"] == condition)]
        if inc.empty and found["problem"].notna().all():
            return (f"{len(found)} runs found, all left out for a damaged file or a config, "
                    "provenance and directory name that disagree (see Warnings)")
        if inc.empty:
            counts = found["status"].value_counts()
            listed = ", ".join(f"{n} {s}" for s, n in counts.items())
            hint = "" if self.options.include_unfinished else "; --include-unfinished uses them"
            return f"{len(found)} runs found ({listed}), none included{hint}"
        if what == "variation":
            return f"{len(inc)} runs included but none has variation.csv"
        if inc["n_generations"].gt(0).any():  # rows, but the first generation ends past the grid
            return (f"{len(inc)} runs included but none has a generation by the grid's end "
                    f"(the first ends at {inc['first_steps'].min():,.0f} steps)")
        return f"{len(inc)} runs included but none has generations.csv rows"


@dataclass
class FigureResult:
    """A figure generator's answer: the files written, or why there is no figure.

    `notes` list parts of a drawn figure that are missing (e.g. one robot's panel).
    """

    key: str
    title: str
    caption: str = ""
    paths: list[Path] = field(default_factory=list)
    missing: str | None = None
    notes: list[str] = field(default_factory=list)


#: A figure generator: (context, output directory) → FigureResult, or a list of them (a
#: generator that draws one figure per robot and condition).
FigureGenerator = Callable[[Context, Path], "FigureResult | list[FigureResult]"]
