"""The paper's figures (2, 3, 4, 6) as PNG and PDF, and the registry the report draws from.

Every figure uses the same condition → colour map, panels about one paper column (3.4 in) wide,
and steps on the x axis with SI prefixes. A generator draws the panels that have data and returns
a `FigureResult` saying what is missing; with no data at all it writes nothing and says why.

Other figures (e.g. the body renderings of Figures 5 and 7) join the report by registering a
generator: ``@register_figure`` on a function ``(Context, Path) -> FigureResult``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from matplotlib.ticker import EngFormatter, MaxNLocator  # noqa: E402
from matplotlib.transforms import offset_copy  # noqa: E402

from .context import Context, FigureGenerator, FigureResult  # noqa: E402
from .display import (  # noqa: E402
    condition_display,
    label,
    ordered_conditions,
    ordered_robots,
    robot_display,
    robot_label,
)

PANEL_WIDTH = 3.4  # inches: one paper column per panel
PANEL_HEIGHT = 2.5
DPI = 200
Y_LABEL = "best post-evaluation"
X_LABEL = "environment steps"

FIGURES: list[FigureGenerator] = []


def register_figure(fn: FigureGenerator) -> FigureGenerator:
    """Add a figure generator to the report (in registration order); returns it unchanged."""
    FIGURES.append(fn)
    return fn


def condition_color(condition: str) -> tuple[float, float, float]:
    """The condition's colour, the same in every figure (`display.condition_display`)."""
    return condition_display(condition).color


def figure_robots(ctx: Context, evolved_bauplan: bool | None = None) -> list[str]:
    """The robots with runs found, in display order; `evolved_bauplan` keeps only the robots
    whose bauplan evolves (True: the chains) or only the hand-designed ones (False)."""
    return [r for r in ordered_robots(ctx.data.runs["robot"])
            if evolved_bauplan is None or robot_display(r).evolved_bauplan == evolved_bauplan]


def found_conditions(ctx: Context, robot: str) -> set[str]:
    runs = ctx.data.runs
    return set(runs.loc[runs["robot"] == robot, "condition"].dropna())


def every_condition(ctx: Context, robots: list[str], paper: list[str]) -> list[str]:
    """`paper` (a figure's conditions in the paper) and every other condition the robots' runs
    have (a plugin's), in display order."""
    found = {c for r in robots for c in found_conditions(ctx, r)}
    return ordered_conditions(set(paper) | found)


def expected(ctx: Context, robot: str, conditions: list[str]) -> list[str]:
    """The conditions of `conditions` a panel of `robot` shows or says are missing: those of the
    paper's design for it (its family of comparisons: chains have no fixed runs) and those its
    runs have; a robot the paper does not have, only the latter."""
    family = robot_display(robot).comparisons or ()
    planned = {c for pair in family for c in pair} | found_conditions(ctx, robot)
    return [c for c in conditions if c in planned]


def panels_text(robots: list[str]) -> str:
    """'(Walker2D)' or '(left to right: Walker2D, HalfCheetah)', for a caption."""
    names = [robot_label(r) for r in robots]
    return f"({names[0]})" if len(names) == 1 else f"(left to right: {', '.join(names)})"


def missing_notes(ctx: Context, robots: list[str], conditions: list[str], what: str) -> list[str]:
    """'cheetah pre-evolved: no runs found' — for each robot, the `expected` conditions without
    data; groups sharing a reason merged. A robot or condition nobody ran is simply absent."""
    by_reason: dict[str, list[str]] = {}
    for robot in robots:
        for c in expected(ctx, robot, conditions):
            reason = ctx.availability(robot, c, what)
            if reason is not None:
                by_reason.setdefault(reason, []).append(f"{robot} {label(c)}")
    return [f"{', '.join(groups)}: {reason}" for reason, groups in by_reason.items()]


def style():
    """The figures' matplotlib style (seaborn's ticks and paper context, no frames)."""
    return plt.rc_context(
        {
            **sns.axes_style("ticks"),
            **sns.plotting_context("paper"),
            "pdf.fonttype": 42,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "legend.frameon": False,
        }
    )


def format_steps_axis(ax, grid_end: float | None, bins: int = 5) -> None:
    """Steps from 0 to the grid's end with SI prefixes (0, 20M, 40M, ...)."""
    ax.xaxis.set_major_formatter(EngFormatter(unit="", sep=""))
    ax.xaxis.set_major_locator(MaxNLocator(nbins=bins, steps=[1, 2, 2.5, 5, 10]))
    ax.set_xlim(0, grid_end)
    ax.set_xlabel(X_LABEL)


def _draw(ax, frame: pd.DataFrame, condition: str, text: str) -> None:
    """One group's mean curve and CI band, labelled `text` in the panel's legend."""
    d = frame.sort_values("steps")
    color = condition_color(condition)
    ax.fill_between(d["steps"], d["ci_low"], d["ci_high"], color=color, alpha=0.25, lw=0)
    ax.plot(d["steps"], d["mean"], color=color, lw=1.2, label=text)


def legends_below(fig, axes) -> None:
    """Every panel its own legend (its groups and their n), under its x axis, tick labels and
    axis label included: never on the data. The depth of each axis' decorations is measured on
    the drawn figure (in points, which the layout does not change), so it holds for any fonts
    and labels; constrained layout then makes room for the legends. None on a panel without
    curves."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        if not handles:
            continue
        decorations = ax.xaxis.get_tightbbox(renderer)
        depth = 0.0 if decorations is None else max(
            0.0, ax.get_window_extent(renderer).y0 - decorations.y0)
        below = offset_copy(ax.transAxes, fig=fig, y=-(depth * 72 / fig.dpi + 3), units="points")
        ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0),
                  bbox_transform=below, borderaxespad=0)


def save_figure(fig, out: Path, key: str, tight: bool = True, pdf: bool = True,
                close: bool = True) -> list[Path]:
    """`out/key.png` (200 dpi) and, with `pdf`, `.pdf` (no creation date); then, with `close`,
    the figure is closed. `tight`: cropped to what is drawn (not needed, and slow, for a figure
    laid out by hand)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{key}.png"] + ([out / f"{key}.pdf"] if pdf else [])
    crop = "tight" if tight else None
    fig.savefig(paths[0], dpi=DPI, bbox_inches=crop)
    if pdf:  # no creation date: the same runs give the same bytes (figures change with data)
        fig.savefig(paths[1], bbox_inches=crop, metadata={"CreationDate": None})
    if close:
        plt.close(fig)
    return paths


def _counts(frame: pd.DataFrame, robot: str, condition: str) -> tuple[int, int]:
    """(runs behind the group's curve, runs left at its last step: fewer where runs end early)."""
    d = frame[(frame["robot"] == robot) & (frame["condition"] == condition)]
    return int(d["n"].max()), int(d.sort_values("steps")["n"].iloc[-1])


def _n_text(frame: pd.DataFrame, robot: str, condition: str) -> str:
    """'co-evolving n = 20' or, where runs end early, 'co-evolving n = 20 (falls to 12)'."""
    n_max, n_last = _counts(frame, robot, condition)
    tail = f" (falls to {n_last} where runs end early)" if n_last < n_max else ""
    return f"{label(condition)} n = {n_max}{tail}"


def _runs_per_group(ctx: Context, frame: pd.DataFrame, panels: list[str],
                    conditions: list[str], what: str) -> str:
    """A caption's 'walker: fixed n = 10, co-evolving n = 10; cheetah: ...'."""
    return "; ".join(
        f"{robot}: " + ", ".join(_n_text(frame, robot, c) for c in conditions
                                 if ctx.availability(robot, c, what) is None)
        for robot in panels)


def legend_text(frame: pd.DataFrame, robot: str, condition: str) -> str:
    """A panel's legend entry, so a figure read alone says its sample sizes: 'co-evolving
    (n = 20)', or 'co-evolving (n = 20, 12 at the end)' where runs end early."""
    n_max, n_last = _counts(frame, robot, condition)
    tail = f", {n_last} at the end" if n_last < n_max else ""
    return f"{label(condition)} (n = {n_max}{tail})"


def ci_text(ctx: Context) -> str:
    o = ctx.options
    return (
        f"{o.confidence:.0%} bootstrapped CI of the mean across runs (BCa, "
        f"{o.curve_resamples:,} resamples per grid point, percentile where BCa is undefined, "
        f"seed {o.seed})"
    ).replace("%", " %")


def curve_figure(
    ctx: Context,
    out: Path,
    *,
    key: str,
    title: str,
    robots: list[str],
    conditions: list[str],
    what: str,
    nobody: str,
) -> FigureResult:
    """Panels of mean best post-evaluation ± CI over steps, one per robot of `robots` that has
    data, each with the `expected` conditions of `conditions` it has. `nobody`: why there is no
    figure when `robots` is empty."""
    frame = ctx.curves
    notes = missing_notes(ctx, robots, conditions, "curves")
    panels = [r for r in robots if any(ctx.availability(r, c) is None for c in conditions)]
    result = FigureResult(key=key, title=title, notes=notes)
    if not panels:
        result.missing = "no data: " + "; ".join(notes) if robots else nobody
        return result
    with style():
        fig, axes = plt.subplots(
            1, len(panels), figsize=(PANEL_WIDTH * len(panels), PANEL_HEIGHT), squeeze=False,
            layout="constrained",
        )
        for ax, robot in zip(axes[0], panels, strict=True):
            for c in conditions:
                d = frame[(frame["robot"] == robot) & (frame["condition"] == c)]
                if len(d):
                    _draw(ax, d, c, legend_text(frame, robot, c))
            ax.set_title(robot_label(robot))
            format_steps_axis(ax, float(ctx.grids[robot][-1]))
        axes[0][0].set_ylabel(Y_LABEL)
        legends_below(fig, axes[0])
        result.paths = save_figure(fig, out, key)
    counts = _runs_per_group(ctx, frame, panels, conditions, "curves")
    result.caption = (
        f"{what} {panels_text(panels)}. Line: mean across runs; shaded: {ci_text(ctx)}. "
        f"Runs per group: {counts}."
    )
    return result


NO_HAND_DESIGNED = "no runs of a robot with a hand-designed bauplan"
NO_CHAINS = "no runs of a robot whose bauplan evolves (the chains)"


@register_figure
def figure2(ctx: Context, out: Path) -> FigureResult:
    """Fixed vs co-evolving, every robot with a hand-designed bauplan (Walker2D, HalfCheetah)."""
    return curve_figure(
        ctx, out, key="figure2", title="Figure 2: fixed vs co-evolving",
        robots=figure_robots(ctx, evolved_bauplan=False), conditions=["fixed", "coevolving"],
        what="Best post-evaluated performance over environment steps, fixed vs co-evolving "
        "morphology", nobody=NO_HAND_DESIGNED,
    )


@register_figure
def figure3(ctx: Context, out: Path) -> FigureResult:
    """Control (top) and body (bottom) variation between successive bests, every robot."""
    key, title = "figure3", "Figure 3: control and body variation"
    robots = figure_robots(ctx)
    rows = [("control", ["fixed", "coevolving"]), ("body", ["coevolving"])]
    vc = ctx.variation_curves
    notes = missing_notes(ctx, robots, ["fixed", "coevolving"], "variation")
    panels = [r for r in robots if (vc["robot"] == r).any()]
    result = FigureResult(key=key, title=title, notes=notes)
    if not panels:
        result.missing = "no variation.csv data: " + "; ".join(notes)
        return result
    with style():
        fig, axes = plt.subplots(
            2, len(panels), figsize=(PANEL_WIDTH * len(panels), 2 * PANEL_HEIGHT * 0.85),
            squeeze=False, sharex="col", layout="constrained",
        )
        for j, robot in enumerate(panels):
            for i, (kind, conditions) in enumerate(rows):
                ax = axes[i][j]
                of_kind = vc[vc["kind"] == kind]
                for c in conditions:
                    d = of_kind[(of_kind["robot"] == robot) & (of_kind["condition"] == c)]
                    if len(d):
                        _draw(ax, d, c, legend_text(of_kind, robot, c))
                if i == 0:
                    ax.set_title(robot_label(robot))
                format_steps_axis(ax, float(ctx.grids[robot][-1]))
                if i == 0:
                    ax.set_xlabel("")
                if j == 0:
                    ax.set_ylabel(f"{kind} variation")
        legends_below(fig, axes.flat)
        result.paths = save_figure(fig, out, key)
    counts = _runs_per_group(ctx, vc[vc["kind"] == "control"], panels, ["fixed", "coevolving"],
                             "variation")
    result.caption = (
        "Mean absolute change of the control (top) and body (bottom) genes between the current "
        "and the previous best individual, recorded every 1e5 steps and averaged within each grid "
        f"interval {panels_text(panels)}. Body variation is shown for co-evolving "
        f"runs only (the body does not change in the other conditions). Shaded: {ci_text(ctx)}. "
        f"Runs per group: {counts}."
    )
    return result


@register_figure
def figure4(ctx: Context, out: Path) -> FigureResult:
    """Fixed, co-evolving, pre-evolved (and any other condition run), every robot with a
    hand-designed bauplan."""
    robots = figure_robots(ctx, evolved_bauplan=False)
    return curve_figure(
        ctx, out, key="figure4", title="Figure 4: fixed, co-evolving, pre-evolved",
        robots=robots,
        conditions=every_condition(ctx, robots, ["fixed", "coevolving", "pre_evolved"]),
        what="Best post-evaluated performance over environment steps in the fixed, co-evolving "
        "and pre-evolved conditions", nobody=NO_HAND_DESIGNED,
    )


@register_figure
def figure6(ctx: Context, out: Path) -> FigureResult:
    """Co-evolving vs pre-evolved (and any other condition run) for the evolved-bauplan
    chains."""
    robots = figure_robots(ctx, evolved_bauplan=True)
    return curve_figure(
        ctx, out, key="figure6", title="Figure 6: chains, co-evolving vs pre-evolved",
        robots=robots, conditions=every_condition(ctx, robots, ["coevolving", "pre_evolved"]),
        what="Best post-evaluated performance over environment steps of agents made of "
        "identical elements whose bauplan evolves, co-evolving vs pre-evolved",
        nobody=NO_CHAINS,
    )
