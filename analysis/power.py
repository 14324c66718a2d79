"""The seeds a significant result would need, per robot and comparison, as a figure.

One panel per comparison (a vs b), one line per robot that made it: the power of its
Bonferroni-corrected two-sided Mann–Whitney test at the observed effect (A12) as the runs per
condition grow, by Noether's approximation (`stats.power_at`; where it crosses 0.8 is the
*seeds* column of the tables). The dot is the study as it stands. It is a planning aid: the
effect observed at small n is itself uncertain (its CI is in the tables).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import figures
from .context import Context, FigureResult
from .display import label, robot_display, robot_label
from .figures import PANEL_HEIGHT, PANEL_WIDTH, legends_below, register_figure
from .stats import MEASURES, POWER, power_at

MEASURE = "final_best_post_eval"  # the paper's measure, the claims'
KEY = "seeds"
DASHES = ["-", "--", "-.", (0, (1, 1))]  # robots with the same effect draw the same curve
TITLE = "Seeds a significant result would need"


def _entry(row, alpha: float) -> str:
    """'Walker2D: A12 = 0.78, n = 10 + 10, needs 23'."""
    head = f"{robot_label(row.robot)}: A12 = {row.A12:.2f}, n = {row.n_a} + {row.n_b}, "
    if row.p_bonferroni < alpha:
        return head + "significant"
    return head + ("never (no effect)" if math.isinf(row.seeds_needed)
                   else f"needs {int(row.seeds_needed)}")


@register_figure
def seeds_figure(ctx: Context, out: Path) -> FigureResult:
    """Power against runs per condition, one panel per comparison, one line per robot."""
    tests = ctx.comparisons[ctx.comparisons["measure"] == MEASURE]
    result = FigureResult(key=KEY, title=TITLE)
    if tests.empty:
        result.missing = "no comparison made on the " + MEASURES[MEASURE]
        return result
    alpha = ctx.options.alpha
    pairs = list(dict.fromkeys(zip(tests["a"], tests["b"], strict=True)))
    needed = tests["seeds_needed"].to_numpy(dtype=float)
    current = np.maximum(tests["n_a"], tests["n_b"]).to_numpy(dtype=float)
    finite = needed[np.isfinite(needed)]
    # up to the largest need within 100 runs per condition, and never short of the study itself
    end = max(20.0, 1.2 * current.max(), 1.1 * finite[finite <= 100].max(initial=0))
    n = np.linspace(2, end, 200)
    with figures.style():
        fig, axes = plt.subplots(1, len(pairs), figsize=(PANEL_WIDTH * len(pairs), PANEL_HEIGHT),
                                 squeeze=False, sharey=True, layout="constrained")
        for ax, (a, b) in zip(axes[0], pairs, strict=True):
            for row in tests[(tests["a"] == a) & (tests["b"] == b)].itertuples():
                level = alpha / row.family_size
                color = robot_display(row.robot).color
                ax.plot(n, power_at(row.A12, level, n), color=color, lw=1.2,
                        ls=DASHES[robot_display(row.robot).order % len(DASHES)],
                        label=_entry(row, alpha))
                now = min(row.n_a, row.n_b)
                ax.plot([now], [power_at(row.A12, level, now)], "o", color=color, ms=3.5)
            ax.axhline(POWER, color="0.5", lw=0.8, ls=":")
            ax.set_title(f"{label(a)} vs {label(b)}")
            ax.set_xlim(0, end)
            ax.set_ylim(0, 1.02)
            ax.set_xlabel("runs per condition")
        axes[0][0].set_ylabel("power (Noether)")
        legends_below(fig, axes[0])
        result.paths = figures.save_figure(fig, out, KEY)
    result.caption = (
        f"Per comparison (panel) and robot (line): the power of the two-sided Mann–Whitney test "
        f"at α = {alpha:g} / the robot's family size (Bonferroni), at the observed A12 on the "
        f"{MEASURES[MEASURE]}, as the runs per condition grow (Noether's approximation); dotted: "
        f"power {POWER:g}, where the line crosses it is the runs a significant result would "
        "need (the legend's 'needs'); dot: this study's runs. A planning aid: the observed A12 "
        "is itself uncertain (its CI is in the statistics tables).")
    return result
