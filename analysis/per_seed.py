"""Per-seed curves: one small-multiples figure per robot × condition, one panel per run.

A mean over runs can be carried by one or two of them (a rare lasting gait), which a mean and
its band cannot show. These figures draw each run's best post-evaluation over steps, seed by
seed, the group's mean curve (Figures 2, 4 and 6's line) in grey behind it, every panel of a
robot on the same axes (all its conditions), so a reader sees which runs carry the mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.text import Text
from matplotlib.ticker import EngFormatter, MaxNLocator

from . import figures
from .context import Context, FigureResult
from .display import label, ordered_conditions, ordered_robots, robot_label
from .figures import X_LABEL, Y_LABEL, condition_color, register_figure

COLUMNS = 5  # panels per row
PANEL_WIDTH, PANEL_HEIGHT = 1.45, 1.05  # inches, with the space between panels
GAP_X, GAP_Y = 0.3, 0.36  # inches between panels (tick labels, the panel's title)
#: margins (inches) around the panels: laid out by hand, as constrained layout and a tight crop
#: of a dozen figures of twenty panels each would take most of an analysis' time
LEFT, RIGHT, BOTTOM, TOP = 0.78, 0.12, 0.55, 0.25
MEAN_GREY = "0.6"


def change_points(steps: np.ndarray, best: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows of a running maximum where it changes, plus its first and last: drawn as steps
    (each value held until the next), the same curve as every row, with far fewer points."""
    if len(best) < 3:
        return steps, best
    keep = np.r_[True, best[1:] != best[:-1]]
    keep[-1] = True
    return steps[keep], best[keep]


def _ticks(locator: MaxNLocator, low: float, high: float) -> np.ndarray:
    ticks = locator.tick_values(low, high)
    return ticks[(ticks >= low - 1e-9 * abs(high - low)) & (ticks <= high + 1e-9 * abs(high - low))]


def key_of(robot: str, condition: str) -> str:
    return f"runs_{robot}_{condition}"


def _panels(gens: pd.DataFrame, runs: pd.DataFrame) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(seed label, steps, best post-evaluation) per run with rows, by seed."""
    out = []
    runs = runs.assign(_s=runs["seed"].fillna(math.inf)).sort_values(["_s", "path"])
    for _, run in runs.iterrows():
        rows = gens[gens["run_id"] == run["run_id"]]
        if rows.empty:
            continue
        seed = "?" if pd.isna(run["seed"]) else str(int(run["seed"]))
        out.append((seed, *change_points(rows["steps"].to_numpy(dtype=float),
                                         rows["best_post_eval"].to_numpy(dtype=float))))
    return out


@dataclass
class Sheet:
    """A figure of `n` panels on a robot's axes, drawn once and filled for each of its
    conditions that has `n` runs: matplotlib's axes cost more to make than to draw again."""

    fig: Figure
    means: list[Line2D]
    runs: list[Line2D]
    titles: list[Text]
    suptitle: Text


def make_sheet(n: int, end: float, ylim: tuple[float, float]) -> Sheet:
    """`n` panels, `COLUMNS` a row, steps 0 to `end` and `ylim` on each; panels placed by hand,
    ticks computed once and titles as texts (shared axes and title placement cost more than
    drawing twenty panels); tick labels on the outer panels (the left column, and a panel with
    none below it)."""
    cols = min(COLUMNS, n)
    rows = math.ceil(n / cols)
    width, height = LEFT + PANEL_WIDTH * cols + RIGHT, BOTTOM + PANEL_HEIGHT * rows + TOP
    xticks = _ticks(MaxNLocator(nbins=3, steps=[1, 2, 2.5, 5, 10]), 0.0, end)
    yticks = _ticks(MaxNLocator(nbins=4), *ylim)
    fig = plt.figure(figsize=(width, height))
    means, runs, titles = [], [], []
    for i in range(n):
        r, c = divmod(i, cols)
        ax = fig.add_axes(((LEFT + c * PANEL_WIDTH) / width,
                           (BOTTOM + (rows - 1 - r) * PANEL_HEIGHT) / height,
                           (PANEL_WIDTH - GAP_X) / width, (PANEL_HEIGHT - GAP_Y) / height))
        means += ax.plot([], [], color=MEAN_GREY, lw=0.8)
        runs += ax.plot([], [], lw=1.0, drawstyle="steps-post")
        titles.append(ax.text(0.5, 1.03, "", transform=ax.transAxes, ha="center", va="bottom",
                              fontsize="small"))
        ax.set_xlim(0, end)
        ax.set_ylim(*ylim)
        ax.set_xticks(xticks)
        ax.set_yticks(yticks)
        ax.xaxis.set_major_formatter(EngFormatter(unit="", sep=""))
        ax.tick_params(labelleft=c == 0, labelbottom=i + cols >= n)
    fig.supxlabel(X_LABEL, fontsize="medium", y=0.02)
    fig.supylabel(Y_LABEL, fontsize="medium", x=0.01)
    suptitle = fig.suptitle("", fontsize="medium", y=1 - 0.06 / height, va="top")
    return Sheet(fig, means, runs, titles, suptitle)


class RobotSheets:
    """One robot's sheets (its steps and `ylim`), one per number of panels, made when first
    asked for and closed together."""

    def __init__(self, end: float, ylim: tuple[float, float]) -> None:
        self.end, self.ylim = end, ylim
        self.made: dict[int, Sheet] = {}

    def __call__(self, n: int) -> Sheet:
        if n not in self.made:
            self.made[n] = make_sheet(n, self.end, self.ylim)
        return self.made[n]

    def __enter__(self) -> RobotSheets:
        return self

    def __exit__(self, *exc: object) -> None:
        for sheet in self.made.values():
            plt.close(sheet.fig)


def seed_figure(ctx: Context, out: Path, robot: str, condition: str,
                sheets: RobotSheets) -> FigureResult:
    """The small multiples of one robot × condition, drawn on its robot's sheet of as many
    panels as it has runs."""
    inc = ctx.selection.included
    runs = inc[(inc["robot"] == robot) & (inc["condition"] == condition)]
    gens = ctx.data.generations
    gens = gens[gens["run_id"].isin(runs["run_id"])]
    key = key_of(robot, condition)
    title = f"Per-seed curves: {robot_label(robot)}, {label(condition)}"
    result = FigureResult(key=key, title=title)
    panels = _panels(gens, runs)
    if not panels:
        result.missing = f"{len(runs)} runs included, none has generations.csv rows"
        return result
    if len(panels) < len(runs):
        result.notes.append(f"{len(runs) - len(panels)} runs without generations.csv rows")
    mean = ctx.curves[(ctx.curves["robot"] == robot) & (ctx.curves["condition"] == condition)]
    sheet = sheets(len(panels))
    for (seed, steps, best), mean_line, run_line, text in zip(
            panels, sheet.means, sheet.runs, sheet.titles, strict=True):
        mean_line.set_data(mean["steps"], mean["mean"])
        run_line.set_data(steps, best)
        run_line.set_color(condition_color(condition))
        text.set_text(f"seed {seed} · {best[-1]:.1f}")
    sheet.suptitle.set_text(f"{robot_label(robot)}, {label(condition)}: each run (grey: the "
                            f"mean of the {len(panels)} runs)")
    # PNG only: a page's figure, read beside the curves (a paper takes Figures 2-7's PDFs)
    result.paths = figures.save_figure(sheet.fig, out, key, tight=False, pdf=False, close=False)
    result.caption = (
        f"Best post-evaluation over environment steps of each {label(condition)} "
        f"{robot_label(robot)} run, one panel per seed (its title: the seed and the run's final "
        f"best post-evaluation); grey: the mean across the {len(panels)} runs, the line of the "
        f"robot's curve figure. Every panel of {robot_label(robot)}, in every condition, has "
        "the same axes.")
    return result


@register_figure
def per_seed(ctx: Context, out: Path) -> list[FigureResult]:
    """One figure per robot × condition with included runs, robots and conditions in display
    order; a robot's figures share one y range."""
    inc = ctx.selection.included
    gens = ctx.data.generations
    results = []
    for robot in ordered_robots(inc["robot"]):
        values = gens.loc[gens["run_id"].isin(inc.loc[inc["robot"] == robot, "run_id"]),
                          "best_post_eval"].to_numpy(dtype=float)
        values = values[np.isfinite(values)]
        low, high = (min(0.0, values.min()), values.max()) if len(values) else (0.0, 1.0)
        pad = 0.05 * (high - low or 1.0)
        ylim = (low - pad if low < 0 else low, high + pad)
        with figures.style(), RobotSheets(float(ctx.grids[robot][-1]), ylim) as sheets:
            for condition in ordered_conditions(inc.loc[inc["robot"] == robot, "condition"]):
                results.append(seed_figure(ctx, out, robot, condition, sheets))
    if not results:
        return [FigureResult(key="runs", title="Per-seed curves", missing="no runs included")]
    return results
