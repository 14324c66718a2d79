"""The paper's statistics: bootstrapped CIs of the mean, Mann–Whitney U, Bonferroni, Vargha–Delaney;
and the robust aggregates beside them: the interquartile mean with its stratified-bootstrap CI
and A12's bootstrap CI (rliable's definitions), which describe and never decide a verdict.

Everything here is a pure function of arrays or tidy frames, so each formula can be checked
against scipy or a hand-computed case.
"""

from __future__ import annotations

import math
import warnings
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

from .display import (
    condition_display,
    condition_sort_key,
    ordered_conditions,
    robot_display,
    robot_sort_key,
)

CONFIDENCE = 0.9
ALPHA = 0.05
POWER = 0.8  # of the test whose seeds `seeds_needed` counts

#: A family of comparisons: pairs (a, b) = "is a different from b", one Bonferroni family.
Family = list[tuple[str, str]]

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


def seeds_needed(effect_a12: float, alpha: float, power: float = POWER) -> float:
    """Runs per condition a two-sided Mann–Whitney test at level `alpha` needs to detect
    `effect_a12` with `power`: Noether's (1987) n = (z₁₋α/2 + z_power)² / (6 (A12 − ½)²)."""
    if not math.isfinite(effect_a12) or effect_a12 == 0.5:
        return math.inf
    z = sps.norm.ppf(1 - alpha / 2) + sps.norm.ppf(power)
    return math.ceil(z * z / (6 * (effect_a12 - 0.5) ** 2))


def power_at(effect_a12: float, alpha: float, n: np.ndarray | float) -> np.ndarray:
    """The power of that test with `n` runs per condition (Noether's formula solved for the
    power): Φ(√(6n) |A12 − ½| − z₁₋α/2); `seeds_needed` is the least n where it reaches 0.8."""
    n = np.asarray(n, dtype=float)
    return sps.norm.cdf(np.sqrt(6 * n) * abs(effect_a12 - 0.5) - sps.norm.ppf(1 - alpha / 2))


# ------------------------------------------------------------------ robust aggregates (rliable)
def iqm(scores: np.ndarray | Sequence[float], axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: the mean of the middle half of the scores, 25 % trimmed at each end
    (rliable's `aggregate_iqm`: `scipy.stats.trim_mean(scores, 0.25)`, over all runs and tasks
    with `axis=None`). A rare success moves it far less than it moves the mean."""
    return sps.trim_mean(np.asarray(scores, dtype=float), 0.25, axis=axis)


def _percentile_ci(values: np.ndarray, confidence: float) -> tuple[float, float]:
    """The percentile interval of bootstrap values (arch's `conf_int(method='percentile')`,
    which rliable uses: numpy's linearly interpolated percentiles at (1 ∓ confidence) / 2)."""
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def stratified_bootstrap_ci(
    scores: np.ndarray | Sequence[float],
    statistic: Callable[[np.ndarray], np.ndarray],
    *,
    n_resamples: int,
    confidence: float = CONFIDENCE,
    rng: np.random.Generator,
) -> tuple[float, float]:
    """rliable's stratified bootstrap CI (`get_interval_estimates`, percentile method) of
    `statistic` over `scores` (runs × tasks; a 1-D array is one task).

    Each resample draws, for every (run, task) cell, a run of the same task with replacement:
    each task (stratum) keeps its own runs. `statistic` maps resamples (resamples × runs ×
    tasks) to one value per resample. rliable draws from NumPy's global generator; this draws
    from `rng`, so each group's CI is seeded by its name. Fewer than two runs: no CI (NaN).
    """
    x = np.asarray(scores, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    n, m = x.shape
    if n < 2:
        return np.nan, np.nan
    idx = rng.integers(0, n, size=(n_resamples, n, m))
    return _percentile_ci(statistic(x[idx, np.arange(m)]), confidence)


def iqm_ci(scores: np.ndarray | Sequence[float], *, n_resamples: int,
           confidence: float = CONFIDENCE, rng: np.random.Generator) -> tuple[float, float]:
    """The IQM's stratified-bootstrap percentile CI (rliable's IQM interval estimate)."""
    return stratified_bootstrap_ci(
        scores, lambda r: iqm(r.reshape(len(r), -1), axis=1), n_resamples=n_resamples,
        confidence=confidence, rng=rng)


def a12_many(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A12 of each row pair of `a` (k × n_a) and `b` (k × n_b): `a12` row by row, over all
    pairs, in chunks of rows of at most a few million pairs."""
    k, na, nb = a.shape[0], a.shape[1], b.shape[1]
    out = np.empty(k)
    step = max(1, 4_000_000 // max(1, na * nb))
    for start in range(0, k, step):
        x, y = a[start:start + step, :, None], b[start:start + step, None, :]
        wins = (x > y).sum(axis=(1, 2)) + 0.5 * (x == y).sum(axis=(1, 2))
        out[start:start + step] = wins / (na * nb)
    return out


def a12_ci(a: Sequence[float], b: Sequence[float], *, n_resamples: int,
           confidence: float = CONFIDENCE, rng: np.random.Generator) -> tuple[float, float]:
    """A12's bootstrap percentile CI, each group's runs resampled independently (rliable's
    `StratifiedIndependentBootstrap`, as for its probability of improvement, which is A12).
    A group of fewer than two runs: no CI (NaN)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or len(b) < 2:
        return np.nan, np.nan
    ia = rng.integers(0, len(a), size=(n_resamples, len(a)))
    ib = rng.integers(0, len(b), size=(n_resamples, len(b)))
    return _percentile_ci(a12_many(a[ia], b[ib]), confidence)


def comparisons_for(robot: str, conditions: Iterable[str],
                    chosen: Sequence[tuple[str, str]] | None = None) -> Family:
    """The family of comparisons planned for `robot`, whose runs have `conditions`.

    `chosen` (the command line's `--compare`) is the family of every robot. Otherwise: for a
    robot of the paper, the paper's family, plus every pair that a condition the paper does
    not have (a plugin's) makes with the robot's other conditions; for any other robot, every
    pair of its conditions. Pairs are (later, earlier) in the conditions' display order.
    """
    if chosen is not None:
        return list(chosen)
    present = ordered_conditions(conditions)
    pairs = [(a, b) for i, b in enumerate(present) for a in present[i + 1:]]
    paper = robot_display(robot).comparisons
    if paper is None:
        return pairs
    new = [(a, b) for a, b in pairs
           if not (condition_display(a).paper and condition_display(b).paper)]
    return list(paper) + new


def families(values: pd.DataFrame,
             chosen: Sequence[tuple[str, str]] | None = None) -> dict[str, Family]:
    """Per robot of `values` (tidy final values), its planned family (`comparisons_for`),
    from the conditions its runs have on any measure."""
    return {str(robot): comparisons_for(str(robot), g["condition"].unique(), chosen)
            for robot, g in values.groupby("robot")}


def final_values(runs: pd.DataFrame) -> pd.DataFrame:
    """Run inventory → tidy (run_id, robot, condition, seed, measure, value), NaNs dropped."""
    cols = ["run_id", "robot", "condition", "seed"]
    long = runs[cols + list(MEASURES)].melt(id_vars=cols, var_name="measure", value_name="value")
    return long.dropna(subset=["value"]).reset_index(drop=True)


def _in_order(frame: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """Rows by measure (MEASURES' order), then robot and condition in display order."""
    sort = {"measure": lambda s: s.map(list(MEASURES).index), "robot": lambda s: s.map(
        robot_sort_key), "condition": lambda s: s.map(condition_sort_key)}
    tmp = frame.assign(**{f"_{k}": sort[k](frame[k]) for k in keys})
    return tmp.sort_values([f"_{k}" for k in keys], kind="stable").drop(
        columns=[f"_{k}" for k in keys]).reset_index(drop=True)


def summarise_groups(
    values: pd.DataFrame, *, n_resamples: int, seed: int, confidence: float = CONFIDENCE
) -> pd.DataFrame:
    """Per robot, condition and measure: n, mean with its bootstrapped CI, median, spread, and
    the interquartile mean with its stratified-bootstrap CI."""
    rows = []
    for (measure, robot, condition), g in values.groupby(["measure", "robot", "condition"]):
        v = g["value"].to_numpy(dtype=float)
        ci = bootstrap_mean_ci(
            v, n_resamples=n_resamples, confidence=confidence,
            rng=rng_for(seed, "final", robot, condition, measure),
        )
        iqm_low, iqm_high = iqm_ci(v, n_resamples=n_resamples, confidence=confidence,
                                   rng=rng_for(seed, "iqm", robot, condition, measure))
        rows.append(
            {
                "robot": robot, "condition": condition, "measure": measure, "n": len(v),
                "mean": ci.mean[0], "ci_low": ci.low[0], "ci_high": ci.high[0],
                "ci_method": ci.method[0], "median": float(np.median(v)),
                "std": float(np.std(v, ddof=1)) if len(v) > 1 else np.nan,
                "min": float(v.min()), "max": float(v.max()),
                "confidence": confidence, "resamples": n_resamples, "seed": seed,
                "iqm": float(iqm(v)), "iqm_ci_low": iqm_low, "iqm_ci_high": iqm_high,
            }
        )
    out = pd.DataFrame(rows)
    return out if out.empty else _in_order(out, ["measure", "robot", "condition"])


def comparisons_not_made(values: pd.DataFrame,
                         chosen: Sequence[tuple[str, str]] | None = None) -> list[str]:
    """One line per robot and measure whose Bonferroni family shrank: the planned comparisons
    (`families`) that could not be made (a group without data) and the family size the made
    ones were corrected for."""
    lines = []
    planned_by_robot = families(values, chosen)
    for robot in sorted(planned_by_robot, key=robot_sort_key):
        planned = planned_by_robot[robot]
        g = values[values["robot"] == robot]
        for measure in MEASURES:
            present = set(g.loc[g["measure"] == measure, "condition"])
            missing = [(a, b) for a, b in planned if a not in present or b not in present]
            if not missing:
                continue
            absent = sorted({c for pair in missing for c in pair} - present, key=condition_sort_key)
            made = len(planned) - len(missing)
            family = (f"the Bonferroni family shrank from {len(planned)} to {made} (p × {made})"
                      if made else f"none of its {len(planned)} comparisons could be made")
            lines.append(
                f"{robot}, {MEASURES[measure]}: {family}; not compared: "
                + ", ".join(f"{a} vs {b}" for a, b in missing)
                + f" (no {', '.join(absent)} data)"
            )
    return lines


def compare_groups(
    values: pd.DataFrame,
    *,
    alpha: float = ALPHA,
    chosen: Sequence[tuple[str, str]] | None = None,
    n_resamples: int = 10_000,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> pd.DataFrame:
    """Each robot's family of comparisons (`families`; `chosen`: the command line's) on each
    final measure, Bonferroni-corrected per robot and measure.

    The family is the comparisons that could be made (both groups have data); a comparison
    whose group is missing is not made and does not count. Beside the test: A12's bootstrap
    CI, and where the difference is not significant the runs per condition it would need.
    """
    rows = []
    planned = families(values, chosen)
    for (measure, robot), g in values.groupby(["measure", "robot"]):
        groups = {c: gg["value"].to_numpy(dtype=float) for c, gg in g.groupby("condition")}
        made = [(a, b) for a, b in planned[robot] if a in groups and b in groups]
        for a, b in made:
            u, p = mann_whitney(groups[a], groups[b])
            p_corrected = float(bonferroni([p], len(made))[0])
            effect = a12(groups[a], groups[b])
            low, high = a12_ci(groups[a], groups[b], n_resamples=n_resamples,
                               confidence=confidence,
                               rng=rng_for(seed, "a12", robot, measure, a, b))
            rows.append(
                {
                    "robot": robot, "measure": measure, "a": a, "b": b,
                    "n_a": len(groups[a]), "n_b": len(groups[b]),
                    "mean_a": float(groups[a].mean()), "mean_b": float(groups[b].mean()),
                    "median_a": float(np.median(groups[a])),
                    "median_b": float(np.median(groups[b])),
                    "U": u, "p": p, "family_size": len(made),
                    "p_bonferroni": p_corrected,
                    "A12": effect,
                    "A12_ci_low": low, "A12_ci_high": high,
                    "seeds_needed": (seeds_needed(effect, alpha / len(made))
                                     if not p_corrected < alpha else np.nan),
                }
            )
    cols = ["robot", "measure", "a", "b", "n_a", "n_b", "mean_a", "mean_b", "median_a",
            "median_b", "U", "p", "family_size", "p_bonferroni", "A12", "significant",
            "A12_ci_low", "A12_ci_high", "seeds_needed"]
    out = pd.DataFrame(rows, columns=[c for c in cols if c != "significant"])
    out.insert(cols.index("significant"), "significant", out["p_bonferroni"] < alpha)
    return out if out.empty else _in_order(out, ["measure", "robot"])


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
