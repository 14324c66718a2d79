"""The paper's claims, each held against a study's statistics.

A claim is *supported*, *contradicted*, or *not significant at this scale*, by a rule fixed here
before any data is seen:

- "a > b" (co-evolving beats fixed, co-evolving beats pre-evolved: Figures 2, 4, 6): the
  paper's measure (final best post-evaluation), two-sided Mann–Whitney U with the Bonferroni
  correction of the main analysis. Supported when significant with A12 > 0.5, contradicted when
  significant with A12 < 0.5.
- "a ≈ b" (pre-evolved does not differ from fixed, Figure 4): contradicted when the difference is
  significant; otherwise the study agrees (which is weak evidence at small n, said so).
- "keeps changing at an almost constant rate" (Figure 3): per co-evolving run, the mean variation
  of the last third of the budget over that of the middle third (the first third is the "initial
  burst"). Supported when the 90 % CI of the mean ratio lies within [1/1.5, 1.5], contradicted
  when it lies outside, otherwise not significant at this scale.

Where a difference is not significant, the seeds per condition that a significant result would
need at the observed effect follow Noether's (1987) formula for the Mann–Whitney test,
n = (z₁₋α/2 + z₁₋β)² / (6 (A12 − ½)²) per group (equal groups, power 0.8, α Bonferroni-corrected;
`stats.seeds_needed`, computed with each comparison). The robust aggregates beside a claim
(A12's bootstrap CI, each side's interquartile mean) describe it; no verdict depends on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .context import Context
from .display import CHAINS, THREE_WAY, label, ordered_robots, robot_display, robot_sort_key
from .stats import bootstrap_mean_ci, rng_for

RATE_BAND = 1.5  # "roughly constant": within this factor
SUPPORTED, CONTRADICTED, NOT_SIGNIFICANT = (
    "supported", "contradicted", "not significant at this scale")


@dataclass(frozen=True)
class Claim:
    robot: str
    a: str
    b: str
    relation: str  # ">" or "≈"
    figure: str

    @property
    def text(self) -> str:
        verb = "beats" if self.relation == ">" else "does not differ from"
        return f"{self.robot}: {label(self.a)} {verb} {label(self.b)}"


def paper_claims(robot: str) -> list[Claim]:
    """The paper's difference claims for `robot`, by its family of comparisons in the paper
    (`display`): a hand-designed bauplan (Walker2D, HalfCheetah: Figures 2 and 4) or an evolved
    one (the chains: Figure 6); none for a robot the paper does not have."""
    family = robot_display(robot).comparisons
    if family == THREE_WAY:
        return [Claim(robot, "coevolving", "fixed", ">", "Fig. 2"),
                Claim(robot, "coevolving", "pre_evolved", ">", "Fig. 4"),
                Claim(robot, "pre_evolved", "fixed", "≈", "Fig. 4")]
    if family == CHAINS:
        return [Claim(robot, "coevolving", "pre_evolved", ">", "Fig. 6")]
    return []


def _difference_claims(ctx: Context) -> list[dict]:
    rows = []
    alpha = ctx.options.alpha
    tests = ctx.comparisons[ctx.comparisons["measure"] == "final_best_post_eval"]
    groups = ctx.groups[ctx.groups["measure"] == "final_best_post_eval"].set_index(
        ["robot", "condition"])["iqm"] if len(ctx.groups) else pd.Series(dtype=float)
    for claim in (c for robot in ordered_robots(tests["robot"]) for c in paper_claims(robot)):
        t = tests[(tests["robot"] == claim.robot) & (tests["a"] == claim.a)
                  & (tests["b"] == claim.b)]
        if t.empty:
            continue
        r = t.iloc[0]
        significant = bool(r["p_bonferroni"] < alpha)
        if claim.relation == ">":
            verdict = (NOT_SIGNIFICANT if not significant
                       else SUPPORTED if r["A12"] > 0.5 else CONTRADICTED)
        else:
            verdict = CONTRADICTED if significant else SUPPORTED
        direction = ">" if r["A12"] > 0.5 else "<" if r["A12"] < 0.5 else "="
        rows.append({
            "robot": claim.robot, "claim": claim.text, "figure": claim.figure,
            "observed": (f"{label(claim.a)} {direction} {label(claim.b)}: means "
                         f"{r['mean_a']:.4g} vs {r['mean_b']:.4g}, A12 = {r['A12']:.2f}, "
                         f"Bonferroni p = {r['p_bonferroni']:.2g}, n = {r['n_a']} + {r['n_b']}"),
            "verdict": verdict, "A12": r["A12"], "p_bonferroni": r["p_bonferroni"],
            "seeds_needed": r["seeds_needed"],
            "A12_ci_low": r["A12_ci_low"], "A12_ci_high": r["A12_ci_high"],
            "iqm_a": groups.get((claim.robot, claim.a), np.nan),
            "iqm_b": groups.get((claim.robot, claim.b), np.nan),
        })
    return rows


def variation_ratios(ctx: Context, kind: str) -> pd.DataFrame:
    """Per co-evolving run: mean `kind` variation in the last third of its budget over the
    middle third's; NaN when its best individual did not change at all in the middle third
    (the ratio is undefined: such runs are counted, never dropped silently)."""
    var = ctx.data.variation
    col = f"{kind}_variation"
    runs = ctx.selection.included
    runs = runs[runs["condition"] == "coevolving"]
    out = []
    for _, run in runs.iterrows():
        v = var[var["run_id"] == run["run_id"]]
        budget = float(run["budget_steps"])
        if col not in v or v.empty or not math.isfinite(budget):
            continue
        middle = v[(v["steps"] > budget / 3) & (v["steps"] <= 2 * budget / 3)][col]
        last = v[v["steps"] > 2 * budget / 3][col]
        if middle.empty or last.empty:
            continue
        ratio = last.mean() / middle.mean() if middle.mean() > 0 else np.nan
        out.append({"run_id": run["run_id"], "robot": run["robot"], "ratio": ratio,
                    "last": last.mean()})
    return pd.DataFrame(out, columns=["run_id", "robot", "ratio", "last"])


def _rate_claims(ctx: Context) -> list[dict]:
    rows = []
    for kind in ("control", "body"):
        ratios = variation_ratios(ctx, kind)
        for robot, everyone in ratios.groupby("robot", sort=True):
            g = everyone[np.isfinite(everyone["ratio"])]
            still = everyone[~np.isfinite(everyone["ratio"])]
            again = int((still["last"] > 0).sum())
            if g.empty:  # said, not dropped: no run has a ratio to test
                observed = (f"last third / middle third of the budget: undefined in all "
                            f"{len(still)} runs (no change in the middle third; {again} of "
                            "them changing again in the last)")
                verdict = NOT_SIGNIFICANT
            else:
                ci = bootstrap_mean_ci(g["ratio"].to_numpy(), n_resamples=ctx.options.resamples,
                                       confidence=ctx.options.confidence,
                                       rng=rng_for(ctx.options.seed, "claims", robot, kind))
                lo, hi, mean = float(ci.low[0]), float(ci.high[0]), float(ci.mean[0])
                if not (math.isfinite(lo) and math.isfinite(hi)):
                    lo = hi = mean
                inside = lo >= 1 / RATE_BAND and hi <= RATE_BAND
                outside = hi < 1 / RATE_BAND or lo > RATE_BAND
                undefined = (f"; {len(still)} left out: no change in the middle third "
                             f"({again} of them changing again in the last)" if len(still)
                             else "")
                observed = (f"last third / middle third of the budget: {mean:.2f} (90 % CI "
                            f"{lo:.2f}–{hi:.2f}), {int((g['last'] > 0).sum())} of {len(g)} "
                            f"runs still changing{undefined}")
                verdict = SUPPORTED if inside else CONTRADICTED if outside else NOT_SIGNIFICANT
            rows.append({
                "robot": robot, "figure": "Fig. 3", "observed": observed, "verdict": verdict,
                "claim": f"{robot}: {kind} parameters of co-evolving runs keep changing at an "
                         "almost constant rate",
                "A12": np.nan, "p_bonferroni": np.nan, "seeds_needed": np.nan,
                "A12_ci_low": np.nan, "A12_ci_high": np.nan, "iqm_a": np.nan, "iqm_b": np.nan,
            })
    return rows


#: The claim table's columns; the robust aggregates after the verdict's (they never decide it).
CLAIM_COLUMNS = ["robot", "claim", "figure", "observed", "verdict", "A12", "p_bonferroni",
                 "seeds_needed", "A12_ci_low", "A12_ci_high", "iqm_a", "iqm_b"]


def claims_table(ctx: Context) -> pd.DataFrame:
    """One row per paper claim the study has data for: robot by robot (display order), each
    robot's differences first, then its rates of change."""
    rows = _difference_claims(ctx) + _rate_claims(ctx)
    rows.sort(key=lambda r: robot_sort_key(r["robot"]))  # stable: keeps the order within a robot
    return pd.DataFrame(rows, columns=CLAIM_COLUMNS)
