"""Ablations: the values of one config key compared on the final measures.

    python -m analysis.ablation <sweep dirs> --key es.decay --out DIR

The reproduction study's first question (docs/results.md) is whether the released code's L2
weight decay beats the paper's L1. Its rule, fixed before the runs: the runs of each value are
pooled over conditions and compared with a two-sided Mann–Whitney U on the final best
post-evaluation; each condition and the `final.json` re-test are reported beside it. The same
measures, bootstrap CIs and tests as the main analysis (`analysis.stats`), one family per scope.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from itertools import combinations
from pathlib import Path

import numpy as np
import pandas as pd

from coevolve import numerics

from . import load
from .context import Options
from .display import condition_sort_key
from .report import fmt_num, fmt_p, md_table
from .stats import MEASURES, a12, bootstrap_mean_ci, mann_whitney, rng_for

POOLED = "pooled"


def ablation_values(runs: pd.DataFrame, key: str) -> pd.DataFrame:
    """Tidy (robot, condition, seed, `key` value, measure, value) of the runs, NaNs dropped."""
    if key not in runs:
        raise KeyError(f"no run has the config key {key!r}")
    cols = ["run_id", "robot", "condition", "seed", key]
    long = runs[cols + list(MEASURES)].melt(id_vars=cols, var_name="measure", value_name="value")
    long = long.rename(columns={key: "level"})
    long["level"] = long["level"].astype(str)
    return long.dropna(subset=["value"]).reset_index(drop=True)


def _scopes(values: pd.DataFrame):
    """(robot, scope, rows): all conditions pooled, then each condition."""
    for robot, r in values.groupby("robot", sort=True):
        yield robot, POOLED, r
        for condition in sorted(r["condition"].unique(), key=condition_sort_key):
            yield robot, condition, r[r["condition"] == condition]


def summarise_levels(values: pd.DataFrame, *, n_resamples: int, seed: int,
                     confidence: float) -> pd.DataFrame:
    """Per robot, scope, measure and level: n, mean with its bootstrapped CI, median."""
    rows = []
    for robot, scope, rows_in in _scopes(values):
        for (measure, level), g in rows_in.groupby(["measure", "level"], sort=True):
            v = g["value"].to_numpy(dtype=float)
            ci = bootstrap_mean_ci(v, n_resamples=n_resamples, confidence=confidence,
                                   rng=rng_for(seed, "ablation", robot, scope, measure, level))
            rows.append({"robot": robot, "scope": scope, "measure": measure, "level": level,
                         "n": len(v), "mean": ci.mean[0], "ci_low": ci.low[0],
                         "ci_high": ci.high[0], "ci_method": ci.method[0],
                         "median": float(np.median(v)), "confidence": confidence,
                         "resamples": n_resamples, "seed": seed})
    return pd.DataFrame(rows)


def compare_levels(values: pd.DataFrame) -> pd.DataFrame:
    """Two-sided Mann–Whitney U and A12 between every pair of levels, per robot, scope and
    measure (a is the later level in sort order: `l2` vs `l1`)."""
    rows = []
    for robot, scope, rows_in in _scopes(values):
        for measure, g in rows_in.groupby("measure", sort=True):
            groups = {lv: gg["value"].to_numpy(dtype=float) for lv, gg in g.groupby("level")}
            for b, a in combinations(sorted(groups), 2):
                u, p = mann_whitney(groups[a], groups[b])
                rows.append({"robot": robot, "scope": scope, "measure": measure, "a": a, "b": b,
                             "n_a": len(groups[a]), "n_b": len(groups[b]),
                             "mean_a": float(groups[a].mean()),
                             "mean_b": float(groups[b].mean()),
                             "median_a": float(np.median(groups[a])),
                             "median_b": float(np.median(groups[b])),
                             "U": u, "p": p, "A12": a12(groups[a], groups[b])})
    return pd.DataFrame(rows)


def write(groups: pd.DataFrame, tests: pd.DataFrame, key: str, out: Path,
          alpha: float) -> Path:
    """ablation_groups.csv, ablation_tests.csv and ablation.md in `out`."""
    out.mkdir(parents=True, exist_ok=True)
    groups.to_csv(out / "ablation_groups.csv", index=False)
    tests.to_csv(out / "ablation_tests.csv", index=False)
    lines = [f"# Ablation: `{key}`", ""]
    for measure, text in MEASURES.items():
        g = groups[groups["measure"] == measure].copy()
        t = tests[tests["measure"] == measure].copy()
        if g.empty:
            continue
        g["mean (90 % CI)"] = [f"{fmt_num(m)} ({fmt_num(lo)}, {fmt_num(hi)})"
                               for m, lo, hi in zip(g["mean"], g["ci_low"], g["ci_high"],
                                                    strict=True)]
        lines += [f"## {text}", "", md_table(g, [("robot", "robot"), ("scope", "scope"),
                                                 ("level", key), ("n", "n"),
                                                 ("mean (90 % CI)", "mean (90 % CI)"),
                                                 ("median", "median")]), ""]
        if not t.empty:
            t["test"] = [f"{a} vs {b}" for a, b in zip(t["a"], t["b"], strict=True)]
            t["p (two-sided)"] = [fmt_p(p) + (" *" if p < alpha else "") for p in t["p"]]
            lines += [md_table(t, [("robot", "robot"), ("scope", "scope"), ("test", "test"),
                                   ("n_a", "n a"), ("n_b", "n b"), ("U", "U"),
                                   ("p (two-sided)", "p (two-sided)"), ("A12", "A12")]),
                      "", f"\\* p < {alpha}.", ""]
    path = out / "ablation.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.ablation", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="+", metavar="SWEEP_DIR")
    p.add_argument("--key", required=True, help="the config key whose values are compared")
    p.add_argument("--out", default="figures/ablation", type=Path)
    p.add_argument("--resamples", type=int, default=Options.resamples)
    p.add_argument("--seed", type=int, default=Options.seed)
    p.add_argument("--alpha", type=float, default=Options.alpha)
    args = p.parse_args(argv)
    try:
        data = load.load(args.dirs)
        runs = load.select(data).included
        values = ablation_values(runs, args.key)
    except (FileNotFoundError, KeyError) as exc:
        print(f"analysis.ablation: {exc.args[0]}", file=sys.stderr)
        return 2
    if values["level"].nunique() < 2:
        print(f"analysis.ablation: the finished runs have only {values['level'].nunique()} "
              f"value(s) of {args.key}; nothing to compare", file=sys.stderr)
        return 2
    groups = summarise_levels(values, n_resamples=args.resamples, seed=args.seed,
                              confidence=Options.confidence)
    tests = compare_levels(values)
    path = write(groups, tests, args.key, args.out, args.alpha)
    print(f"analysis.ablation: {values['run_id'].nunique()} runs; wrote {path}")
    return 0


if __name__ == "__main__":
    numerics.ensure_pinned()  # the committed tables reproduce to the last digit on any CPU
    sys.exit(main())
