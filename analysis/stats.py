"""The paper's statistics: bootstrapped CIs of the mean, Mann–Whitney U, Bonferroni, Vargha–Delaney.

Everything here is a pure function of arrays or tidy frames, so each formula can be checked
against scipy or a hand-computed case.
"""

from __future__ import annotations

import warnings
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

CONFIDENCE = 0.9
ALPHA = 0.05

#: The comparisons the paper makes, per robot, as (a, b) = "is a different from b".
#: Each robot's list is one Bonferroni family.
PAPER_COMPARISONS: dict[str, list[tuple[str, str]]] = {
    "walker": [("coevolving", "fixed"), ("coevolving", "pre_evolved"), ("pre_evolved", "fixed")],
    "cheetah": [("coevolving", "fixed"), ("coevolving", "pre_evolved"), ("pre_evolved", "fixed")],
    "chain7": [("coevolving", "pre_evolved")],
    "chain13": [("coevolving", "pre_evolved")],
}
CONDITION_ORDER = ["fixed", "coevolving", "pre_evolved"]
ROBOT_ORDER = ["walker", "cheetah", "chain7", "chain13"]

#: Final-performance measures: column of the run inventory → what it means.
MEASURES: dict[str, str] = {
    "final_best_post_eval": "best post-evaluation at the end of the budget",
    "final_retest": "re-test of the best individual (final.json)",
}


def rng_for(seed: int, *key: object) -> np.random.Generator:
    """A generator that depends only on `seed` and `key`, so results don't depend on call order."""
    words = [zlib.crc32(repr(k).encode()) for k in key]
    return np.random.default_rng([int(seed), *words])


@dataclass
class CIResult:
    """Columnwise mean and CI; `method` is 'BCa', 'percentile', 'constant' or 'none' per column."""

    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray
    method: np.ndarray


def bootstrap_mean_ci(
    data: np.ndarray | Sequence[float],
    *,
    n_resamples: int = 10_000,
    confidence: float = CONFIDENCE,
    rng: np.random.Generator | int | None = None,
) -> CIResult:
    """Mean and bootstrapped CI of each column of `data` (runs × points), NaN meaning missing.

    BCa (`scipy.stats.bootstrap`), vectorised over all columns that have the same runs present
    (one call per missing-data pattern, usually one per group). Where BCa is undefined (NaN, e.g.
    a jackknife with no spread) the percentile interval is used; all-equal values give the value
    itself; fewer than two values give no CI (NaN).
    """
    x = np.asarray(data, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    k = x.shape[1]
    present = ~np.isnan(x)
    n = present.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, np.nansum(x, axis=0) / np.maximum(n, 1), np.nan)
    low = np.full(k, np.nan)
    high = np.full(k, np.nan)
    method = np.full(k, "none", dtype=object)

    xmin = np.where(present, x, np.inf).min(axis=0, initial=np.inf)
    xmax = np.where(present, x, -np.inf).max(axis=0, initial=-np.inf)
    constant = (n >= 2) & (xmin == xmax)
    low[constant] = high[constant] = mean[constant]
    method[constant] = "constant"

    todo = np.flatnonzero((n >= 2) & ~constant)
    patterns: dict[bytes, list[int]] = {}
    for j in todo:
        patterns.setdefault(present[:, j].tobytes(), []).append(int(j))
    for cols in patterns.values():
        rows = present[:, cols[0]]
        sub = x[np.ix_(rows, cols)]
        lo, hi = _bootstrap(sub, "BCa", n_resamples, confidence, rng)
        method[cols] = "BCa"
        bad = ~(np.isfinite(lo) & np.isfinite(hi))
        if bad.any():
            plo, phi = _bootstrap(sub[:, bad], "percentile", n_resamples, confidence, rng)
            lo[bad], hi[bad] = plo, phi
            method[np.asarray(cols)[bad]] = "percentile"
        low[cols], high[cols] = lo, hi
    return CIResult(mean, low, high, n, method)


def _bootstrap(sub: np.ndarray, how: str, n_resamples: int, confidence: float, rng):
    # a degenerate BCa warns and returns NaN; the NaN is what triggers the fallback
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sps.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        res = sps.bootstrap(
            (sub,), np.mean, n_resamples=n_resamples, vectorized=True, axis=0,
            confidence_level=confidence, method=how, rng=rng,
            batch=max(1, 4_000_000 // max(1, sub.size)),
        )
    ci = res.confidence_interval
    return np.atleast_1d(np.asarray(ci.low, dtype=float)), np.atleast_1d(
        np.asarray(ci.high, dtype=float)
    )


def mann_whitney(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Two-sided Mann–Whitney U (scipy's U of `a`, scipy's p); NaN when a sample is empty."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        return np.nan, np.nan
    res = sps.mannwhitneyu(a, b, alternative="two-sided")
    return float(res.statistic), float(res.pvalue)


def a12(a: Sequence[float], b: Sequence[float]) -> float:
    """Vargha–Delaney A12 = P(a > b) + 0.5 P(a = b) over all pairs (0.5 = no effect)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        return np.nan
    diff = a[:, None] - b[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def bonferroni(pvalues: Sequence[float], m: int | None = None) -> np.ndarray:
    """p × m, capped at 1, where m is the family size (default: the number of p-values)."""
    p = np.asarray(pvalues, dtype=float)
    m = len(p) if m is None else m
    return np.minimum(p * m, 1.0)


def comparisons_for(robot: str, conditions: Iterable[str]) -> list[tuple[str, str]]:
    """The paper's comparisons for `robot`; for a robot the paper doesn't have, all pairs."""
    if robot in PAPER_COMPARISONS:
        return list(PAPER_COMPARISONS[robot])
    present = sorted(set(conditions), key=condition_sort_key)
    return [(a, b) for i, b in enumerate(present) for a in present[i + 1 :]]


def condition_sort_key(condition: str) -> tuple[int, str]:
    order = CONDITION_ORDER.index(condition) if condition in CONDITION_ORDER else 99
    return order, condition


def robot_sort_key(robot: str) -> tuple[int, str]:
    """The paper's order (walker, cheetah, chain7, chain13), then any other robot by name."""
    return (ROBOT_ORDER.index(robot) if robot in ROBOT_ORDER else 99), robot


def final_values(runs: pd.DataFrame) -> pd.DataFrame:
    """Run inventory → tidy (run_id, robot, condition, seed, measure, value), NaNs dropped."""
    cols = ["run_id", "robot", "condition", "seed"]
    long = runs[cols + list(MEASURES)].melt(id_vars=cols, var_name="measure", value_name="value")
    return long.dropna(subset=["value"]).reset_index(drop=True)


def summarise_groups(
    values: pd.DataFrame, *, n_resamples: int, seed: int, confidence: float = CONFIDENCE
) -> pd.DataFrame:
    """Per robot, condition and measure: n, mean with its bootstrapped CI, median, spread."""
    rows = []
    for (measure, robot, condition), g in values.groupby(["measure", "robot", "condition"]):
        v = g["value"].to_numpy(dtype=float)
        ci = bootstrap_mean_ci(
            v, n_resamples=n_resamples, confidence=confidence,
            rng=rng_for(seed, "final", robot, condition, measure),
        )
        rows.append(
            {
                "robot": robot, "condition": condition, "measure": measure, "n": len(v),
                "mean": ci.mean[0], "ci_low": ci.low[0], "ci_high": ci.high[0],
                "ci_method": ci.method[0], "median": float(np.median(v)),
                "std": float(np.std(v, ddof=1)) if len(v) > 1 else np.nan,
                "min": float(v.min()), "max": float(v.max()),
                "confidence": confidence, "resamples": n_resamples, "seed": seed,
            }
        )
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    out["_o"] = out["condition"].map(condition_sort_key)
    out["_r"] = out["robot"].map(robot_sort_key)
    out["_m"] = out["measure"].map(list(MEASURES).index)
    out = out.sort_values(["_m", "_r", "_o"]).drop(columns=["_o", "_r", "_m"])
    return out.reset_index(drop=True)


def comparisons_not_made(values: pd.DataFrame) -> list[str]:
    """One line per robot whose Bonferroni family shrank: the paper's comparisons that could not
    be made (a group without data) and the family size the made ones were corrected for."""
    lines = []
    for robot, g in values.groupby("robot", sort=False):
        shrunk = {}
        for measure, gm in g.groupby("measure"):
            present = set(gm["condition"])
            planned = comparisons_for(str(robot), present)
            missing = [(a, b) for a, b in planned if a not in present or b not in present]
            if missing:
                shrunk[measure] = (planned, missing, present)
        for measure, (planned, missing, present) in shrunk.items():
            absent = sorted({c for pair in missing for c in pair} - present, key=condition_sort_key)
            made = len(planned) - len(missing)
            family = (f"the Bonferroni family shrank from {len(planned)} to {made} (p × {made})"
                      if made else f"none of its {len(planned)} comparisons could be made")
            lines.append(
                f"{robot}, {MEASURES.get(str(measure), measure)}: {family}; not compared: "
                + ", ".join(f"{a} vs {b}" for a, b in missing)
                + f" (no {', '.join(absent)} data)"
            )
    return lines


def compare_groups(values: pd.DataFrame, *, alpha: float = ALPHA) -> pd.DataFrame:
    """The paper's comparisons on each final measure, Bonferroni-corrected per robot and measure.

    The family of a robot is the comparisons that could be made (both groups have data); a
    comparison whose group is missing is not made and does not count.
    """
    rows = []
    for (measure, robot), g in values.groupby(["measure", "robot"]):
        groups = {c: gg["value"].to_numpy(dtype=float) for c, gg in g.groupby("condition")}
        made = [(a, b) for a, b in comparisons_for(robot, groups) if a in groups and b in groups]
        for a, b in made:
            u, p = mann_whitney(groups[a], groups[b])
            rows.append(
                {
                    "robot": robot, "measure": measure, "a": a, "b": b,
                    "n_a": len(groups[a]), "n_b": len(groups[b]),
                    "mean_a": float(groups[a].mean()), "mean_b": float(groups[b].mean()),
                    "median_a": float(np.median(groups[a])),
                    "median_b": float(np.median(groups[b])),
                    "U": u, "p": p, "family_size": len(made),
                    "p_bonferroni": float(bonferroni([p], len(made))[0]),
                    "A12": a12(groups[a], groups[b]),
                }
            )
    cols = ["robot", "measure", "a", "b", "n_a", "n_b", "mean_a", "mean_b", "median_a",
            "median_b", "U", "p", "family_size", "p_bonferroni", "A12", "significant"]
    out = pd.DataFrame(rows, columns=cols[:-1])
    out["significant"] = out["p_bonferroni"] < alpha
    if not out.empty:
        out["_m"] = out["measure"].map(list(MEASURES).index)
        out["_r"] = out["robot"].map(robot_sort_key)
        out = out.sort_values(["_m", "_r"], kind="stable").drop(columns=["_m", "_r"])
    return out.reset_index(drop=True)


def curve_stats(
    aligned: pd.DataFrame,
    grids: Mapping[str, np.ndarray],
    *,
    n_resamples: int,
    seed: int,
    confidence: float = CONFIDENCE,
    purpose: str = "curve",
) -> pd.DataFrame:
    """Per robot, condition and grid point: n, mean and bootstrapped CI across runs.

    One vectorised bootstrap per group (all grid points at once). Grid points no run reaches
    are left out.
    """
    from .grid import to_matrix

    parts = []
    for (robot, condition), g in aligned.groupby(["robot", "condition"]):
        grid = grids[robot]
        m = to_matrix(g, grid)
        ci = bootstrap_mean_ci(
            m, n_resamples=n_resamples, confidence=confidence,
            rng=rng_for(seed, purpose, robot, condition),
        )
        part = pd.DataFrame(
            {"robot": robot, "condition": condition, "steps": grid, "n": ci.n, "mean": ci.mean,
             "ci_low": ci.low, "ci_high": ci.high, "ci_method": ci.method}
        )
        parts.append(part[part["n"] > 0])
    cols = ["robot", "condition", "steps", "n", "mean", "ci_low", "ci_high", "ci_method"]
    if not parts:
        return pd.DataFrame(columns=cols)
    return pd.concat(parts, ignore_index=True)[cols]
