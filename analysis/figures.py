"""The paper's figures (2, 3, 4, 6) as PNG and PDF, and the registry the report draws from.

Every figure uses the same condition → colour map, panels about one paper column (3.4 in) wide,
and steps on the x axis with SI prefixes. A generator draws the panels that have data and returns
a `FigureResult` saying what is missing; with no data at all it writes nothing and says why.

Other figures (e.g. the body renderings of Figures 5 and 7) join the report by registering a
generator: ``@register_figure`` on a function ``(Context, Path) -> FigureResult``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from matplotlib.ticker import EngFormatter, MaxNLocator  # noqa: E402

from .context import Context, FigureGenerator, FigureResult  # noqa: E402

_PALETTE = sns.color_palette("colorblind")
#: One colour per condition, in every figure: its registered colour, else a spare one.
CONDITION_COLORS: dict[str, tuple[float, float, float]] = {}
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


def _registered_condition(condition: str):
    from coevolve.evolution import conditions

    return conditions.condition(condition) if condition in conditions.CONDITIONS else None


def condition_color(condition: str) -> tuple[float, float, float]:
    """The condition's registered colour; one without takes the palette's spare ones."""
    if condition not in CONDITION_COLORS:
        from coevolve.evolution import conditions

        taken = [matplotlib.colors.to_rgb(c.colour) for c in conditions.CONDITIONS if c.colour]
        found = _registered_condition(condition)
        if found is not None and found.colour:
            CONDITION_COLORS[condition] = matplotlib.colors.to_rgb(found.colour)
        else:
            spare = [c for c in _PALETTE if c not in taken]
            used = [c for c in CONDITION_COLORS.values() if c in spare]
            CONDITION_COLORS[condition] = spare[len(used) % len(spare)]
    return CONDITION_COLORS[condition]


def label(condition: str) -> str:
    """The condition's registered label (a condition no package registers: its name)."""
    found = _registered_condition(condition)
    return found.label if found is not None else condition


@dataclass(frozen=True)
class RobotFacts:
    """How figures show a robot: its label, and the pixels of one picture of its body."""

    label: str
    picture: tuple[int, int] = (240, 160)


def robot_facts(robot: str) -> RobotFacts:
    """A robot's display facts, from its registration (coevolve.robots); a robot no installed
    package registers (runs read from elsewhere) is shown by its name."""
    from coevolve import robots

    if robot not in robots.ROBOTS:
        return RobotFacts(robot)
    registered = robots.robot(robot)
    return RobotFacts(registered.label, registered.picture)


def robot_label(robot: str) -> str:
    return robot_facts(robot).label


def missing_notes(ctx: Context, robots: list[str], conditions: list[str], what: str) -> list[str]:
    """'chain7 co-evolving, chain7 pre-evolved: no runs found' — groups sharing a reason merged."""
    by_reason: dict[str, list[str]] = {}
    for robot in robots:
        for c in conditions:
            reason = ctx.availability(robot, c, what)
            if reason is not None:
                by_reason.setdefault(reason, []).append(f"{robot} {label(c)}")
    return [f"{', '.join(groups)}: {reason}" for reason, groups in by_reason.items()]


def _style():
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


def _format_axis(ax, grid_end: float | None) -> None:
    ax.xaxis.set_major_formatter(EngFormatter(unit="", sep=""))
    ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
    ax.set_xlim(0, grid_end)
    ax.set_xlabel(X_LABEL)


def _draw(ax, frame: pd.DataFrame, condition: str, text: str) -> None:
    """One group's mean curve and CI band, labelled `text` in the panel's legend."""
    d = frame.sort_values("steps")
    color = condition_color(condition)
    ax.fill_between(d["steps"], d["ci_low"], d["ci_high"], color=color, alpha=0.25, lw=0)
    ax.plot(d["steps"], d["mean"], color=color, lw=1.2, label=text)


def _legend(ax, loc: str) -> None:
    """Every panel its own legend (its groups and their n); none on a panel without curves."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc=loc)


def _save(fig, out: Path, key: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{key}.png", out / f"{key}.pdf"]
    fig.savefig(paths[0], dpi=DPI, bbox_inches="tight")
    # no creation date: the same runs give the same bytes (committed figures change only with data)
    fig.savefig(paths[1], bbox_inches="tight", metadata={"CreationDate": None})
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
) -> FigureResult:
    """Panels of mean best post-evaluation ± CI over steps, one per robot that has data."""
    frame = ctx.curves
    notes = missing_notes(ctx, robots, conditions, "curves")
    panels = [r for r in robots if any(ctx.availability(r, c) is None for c in conditions)]
    result = FigureResult(key=key, title=title, notes=notes)
    if not panels:
        result.missing = "no data: " + "; ".join(notes)
        return result
    with _style():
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
            _format_axis(ax, float(ctx.grids[robot][-1]))
            _legend(ax, "lower right")
        axes[0][0].set_ylabel(Y_LABEL)
        result.paths = _save(fig, out, key)
    counts = _runs_per_group(ctx, frame, panels, conditions, "curves")
    result.caption = (
        f"{what} Line: mean across runs; shaded: {ci_text(ctx)}. Runs per group: {counts}."
    )
    return result


@register_figure
def figure2(ctx: Context, out: Path) -> FigureResult:
    """Fixed vs co-evolving, Walker2D and HalfCheetah."""
    return curve_figure(
        ctx, out, key="figure2", title="Figure 2: fixed vs co-evolving",
        robots=["walker", "cheetah"], conditions=["fixed", "coevolving"],
        what="Best post-evaluated performance over environment steps, fixed vs co-evolving "
        "morphology (left Walker2D, right HalfCheetah).",
    )


@register_figure
def figure3(ctx: Context, out: Path) -> FigureResult:
    """Control (top) and body (bottom) variation between successive bests, walker and cheetah."""
    key, title = "figure3", "Figure 3: control and body variation"
    robots = ["walker", "cheetah"]
    rows = [("control", ["fixed", "coevolving"]), ("body", ["coevolving"])]
    vc = ctx.variation_curves
    notes = missing_notes(ctx, robots, ["fixed", "coevolving"], "variation")
    panels = [r for r in robots if (vc["robot"] == r).any()]
    result = FigureResult(key=key, title=title, notes=notes)
    if not panels:
        result.missing = "no variation.csv data: " + "; ".join(notes)
        return result
    with _style():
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
                _legend(ax, "upper right")
                if i == 0:
                    ax.set_title(robot_label(robot))
                _format_axis(ax, float(ctx.grids[robot][-1]))
                if i == 0:
                    ax.set_xlabel("")
                if j == 0:
                    ax.set_ylabel(f"{kind} variation")
        result.paths = _save(fig, out, key)
    counts = _runs_per_group(ctx, vc[vc["kind"] == "control"], panels, ["fixed", "coevolving"],
                             "variation")
    result.caption = (
        "Mean absolute change of the control (top) and body (bottom) genes between the current "
        "and the previous best individual, recorded every 1e5 steps and averaged within each grid "
        "interval (left Walker2D, right HalfCheetah). Body variation is shown for co-evolving "
        f"runs only (the body does not change in the other conditions). Shaded: {ci_text(ctx)}. "
        f"Runs per group: {counts}."
    )
    return result


@register_figure
def figure4(ctx: Context, out: Path) -> FigureResult:
    """Fixed, co-evolving and pre-evolved, Walker2D and HalfCheetah."""
    return curve_figure(
        ctx, out, key="figure4", title="Figure 4: fixed, co-evolving, pre-evolved",
        robots=["walker", "cheetah"], conditions=["fixed", "coevolving", "pre_evolved"],
        what="Best post-evaluated performance over environment steps in the fixed, co-evolving "
        "and pre-evolved conditions (left Walker2D, right HalfCheetah).",
    )


@register_figure
def figure6(ctx: Context, out: Path) -> FigureResult:
    """Co-evolving vs pre-evolved for the evolved-bauplan chains."""
    return curve_figure(
        ctx, out, key="figure6", title="Figure 6: chains, co-evolving vs pre-evolved",
        robots=["chain7", "chain13"], conditions=["coevolving", "pre_evolved"],
        what="Best post-evaluated performance over environment steps of agents made of 7 (left) "
        "and 13 (right) identical elements, co-evolving vs pre-evolved.",
    )

