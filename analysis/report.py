"""Write the tables (CSV + Markdown) and `report.md`, which embeds the figures and states each test.

The report is the paper's results section in checkable form: which runs went in and which did not
(and why), every warning, each figure with its caption or the reason it is missing, and one
sentence per Mann–Whitney test with U, p, Bonferroni-corrected p, A12 and n.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from . import stats
from .claims import claims_table
from .context import Context, FigureResult
from .display import condition_sort_key, label, robot_label, robot_sort_key
from .load import FAILED, FINISHED, UNFINISHED
from .stats import MEASURES


def fmt_p(p: float) -> str:
    """p-values: 3 decimals, 2 significant digits below 0.01, '1' when capped."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "n/a"
    if p >= 1:
        return "1"
    return f"{p:.2g}" if p < 0.01 else f"{p:.3f}"


def fmt_steps(steps: float) -> str:
    """1e8 → '100M', 2.5e5 → '250k' (the figures' axis notation)."""
    from matplotlib.ticker import EngFormatter

    return EngFormatter(unit="", sep="")(float(steps))


def fmt_num(x: object, digits: int = 4) -> str:
    if x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _seed_ranges(seeds: Sequence[int]) -> str:
    """(0, 1, 2, 5) -> 'seeds 0-2, 5'."""
    parts: list[str] = []
    for s in sorted(seeds):
        if parts and parts[-1].split("-")[-1] == str(s - 1):
            parts[-1] = f"{parts[-1].split('-')[0]}-{s}"
        else:
            parts.append(str(s))
    return "seeds " + ", ".join(parts)


def md_table(df: pd.DataFrame, columns: Sequence[tuple[str, str]] | None = None) -> str:
    """A Markdown table of `df`; `columns` = [(column, header), ...] (default: all, as named)."""
    columns = columns or [(c, c) for c in df.columns]
    head = "| " + " | ".join(h for _, h in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    lines = [head, rule]
    for _, row in df.iterrows():
        cells = []
        for col, _ in columns:
            v = row[col]
            text = fmt_p(v) if col.startswith("p") and isinstance(v, float) else fmt_num(v)
            cells.append(text.replace("|", "\\|").replace("\n", " "))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sentence(row: pd.Series, alpha: float) -> str:
    """'co-evolving > fixed on walker: U = 380, p = …, Bonferroni-corrected p = …, A12 = …'."""
    a12 = row["A12"]
    sym = ">" if a12 > 0.5 else "<" if a12 < 0.5 else "="
    verdict = "significant" if row["p_bonferroni"] < alpha else "not significant"
    return (
        f"{label(row['a'])} {sym} {label(row['b'])} on {row['robot']}: "
        f"U = {row['U']:g}, p = {fmt_p(row['p'])}, "
        f"Bonferroni-corrected p = {fmt_p(row['p_bonferroni'])} "
        f"(× {row['family_size']}; {verdict} at α = {alpha:g}), "
        f"A12 = {a12:.2f}, n = {row['n_a']} + {row['n_b']}."
    )


#: Columns of `stats.csv` added after its first ones (robust aggregates, seeds needed): a
#: table only grows at its end, so every earlier column keeps its place.
ADDED_TEST_COLUMNS = ["A12_ci_low", "A12_ci_high", "seeds_needed"]


def stats_table(ctx: Context) -> pd.DataFrame:
    """The comparisons with each side's mean CI and the bootstrap settings, then A12's CI, the
    seeds a significant result would need and each side's IQM with its CI: `stats.csv`."""
    comp = ctx.comparisons.copy()
    g = ctx.groups
    if comp.empty or g.empty:
        return comp
    added = comp[ADDED_TEST_COLUMNS]
    comp = comp.drop(columns=ADDED_TEST_COLUMNS)

    def sides(columns: list[str]) -> pd.DataFrame:
        out = comp[["robot", "measure", "a", "b"]]
        for s in ("a", "b"):
            out = out.merge(
                g[["robot", "condition", "measure", *columns]].rename(
                    columns={"condition": s, **{c: f"{c}_{s}" for c in columns}}),
                on=["robot", "measure", s], how="left",
            )
        return out.drop(columns=["robot", "measure", "a", "b"])

    o = ctx.options
    return pd.concat([
        comp, sides(["ci_low", "ci_high", "ci_method"]).assign(
            confidence=o.confidence, resamples=o.resamples, bootstrap_seed=o.seed,
            alpha=o.alpha),
        added, sides(["iqm", "iqm_ci_low", "iqm_ci_high"]),
    ], axis=1)


def core_hours(runs: pd.DataFrame) -> float:
    """Compute the runs used: each run's evolution wall time (generations.csv, summed over its
    sessions) times its evaluation workers (1 when the config does not say). Wall clock, so
    time a run spent paused or sharing its core counts too: an upper bound on CPU time."""
    if "evaluation.workers" in runs.columns:
        workers = pd.to_numeric(runs["evaluation.workers"], errors="coerce").fillna(1)
    else:
        workers = pd.Series(1.0, index=runs.index)
    return float((runs["wall_seconds"] * workers).sum(min_count=1) / 3600)


def run_counts(ctx: Context) -> pd.DataFrame:
    runs = ctx.data.runs
    inc = set(ctx.selection.included["run_id"])
    rows = []
    for (robot, condition), g in runs.groupby(["robot", "condition"]):
        st = g["status"]
        rows.append({
            "robot": robot, "condition": label(condition), "_r": robot_sort_key(robot),
            "_o": condition_sort_key(condition),
            "found": len(g), "finished": int((st == FINISHED).sum()),
            "unfinished": int((st == UNFINISHED).sum()), "failed": int((st == FAILED).sum()),
            "included": int(g["run_id"].isin(inc).sum()),
            "env steps (M)": f"{g['last_steps'].sum() / 1e6:,.2f}",
            "core-hours (wall clock)": fmt_num(core_hours(g), 3),
        })
    df = pd.DataFrame(rows)
    return df.sort_values(["_r", "_o"]).drop(columns=["_r", "_o"]) if len(df) else df


def runs_record(ctx: Context) -> pd.DataFrame:
    """Every run found, with why the statistics left it out (`reason`, the selection's: an
    unfinished run, a seed not asked for) and, last, whether they took it (`included`)."""
    runs = ctx.data.runs.copy()
    excluded = ctx.selection.excluded["reason"]
    runs.loc[excluded.index, "reason"] = excluded
    runs["included"] = runs.index.isin(ctx.selection.included.index)
    return runs


def _write_tables(ctx: Context, out: Path) -> dict[str, Path]:
    paths = {
        "stats": out / "stats.csv", "stats_md": out / "stats.md", "groups": out / "groups.csv",
        "curves": out / "curves.csv", "variation": out / "variation_curves.csv",
        "runs": out / "runs.csv", "claims": out / "claims.csv",
        "runs_md": out / "runs.md", "claims_md": out / "claims.md",
    }
    claims_table(ctx).to_csv(paths["claims"], index=False)
    table = stats_table(ctx)
    table.to_csv(paths["stats"], index=False)
    ctx.groups.to_csv(paths["groups"], index=False)
    ctx.curves.to_csv(paths["curves"], index=False)
    ctx.variation_curves.to_csv(paths["variation"], index=False)
    runs_record(ctx).to_csv(paths["runs"], index=False)
    paths["stats_md"].write_text(
        "# Statistics\n\n" + _groups_md(ctx) + "\n\n" + _comparisons_md(ctx) + "\n"
    )
    counts = run_counts(ctx)
    paths["runs_md"].write_text(md_table(counts) + "\n" if len(counts) else "No runs.\n")
    paths["claims_md"].write_text("\n".join(_claims_md(ctx)[2:]) or "No claims to test.\n")
    return paths


def fmt_interval(low: object, high: object, digits: int = 4) -> str:
    """'120.1–260.4'; empty when there is no interval."""
    if not all(isinstance(x, float) and math.isfinite(x) for x in (low, high)):
        return ""
    return f"{fmt_num(low, digits)}–{fmt_num(high, digits)}"


def fmt_estimate(value: object, low: object, high: object, digits: int = 4) -> str:
    """'172.3 (120.1–260.4)', or the value alone where it has no interval."""
    interval = fmt_interval(low, high, digits)
    return fmt_num(value, digits) + (f" ({interval})" if interval else "")


def _seeds(n: float) -> str:
    return "—" if not np.isfinite(n) else "never (no effect)" if n == np.inf else f"{int(n)}"


def _groups_md(ctx: Context) -> str:
    g = ctx.groups
    if g.empty:
        return "No final-performance data."
    o = ctx.options
    parts = [
        (f"Final performance per group: mean with its {o.confidence:.0%} bootstrapped CI "
         f"(BCa, {o.resamples:,} resamples, seed {o.seed}; percentile where BCa is undefined). "
         f"IQM: the interquartile mean (of the middle half of the runs, so a rare success "
         f"moves it less than the mean) with its {o.confidence:.0%} stratified-bootstrap "
         f"percentile CI (rliable's definitions).").replace("%", " %")
    ]
    for measure, desc in MEASURES.items():
        gm = g[g["measure"] == measure].assign(
            condition=lambda d: d["condition"].map(label),
            iqm_text=lambda d: [fmt_estimate(*r) for r in
                                d[["iqm", "iqm_ci_low", "iqm_ci_high"]].itertuples(index=False)])
        if gm.empty:
            continue
        parts.append(f"\n**{desc}**\n")
        parts.append(md_table(gm, [
            ("robot", "robot"), ("condition", "condition"), ("n", "n"), ("mean", "mean"),
            ("ci_low", "CI low"), ("ci_high", "CI high"), ("ci_method", "CI method"),
            ("median", "median"), ("std", "sd"), ("iqm_text", "IQM (CI)"),
        ]))
    return "\n".join(parts)


def _comparisons_md(ctx: Context) -> str:
    c = ctx.comparisons
    shrank = "".join(f"\n- {line}" for line in ctx.not_compared)
    if c.empty:
        return "No comparison could be made (each needs both groups to have data)." + shrank
    o = ctx.options
    parts = [
        "Two-sided Mann–Whitney U tests; Bonferroni correction over the comparisons made for a "
        "robot on a measure (p × family size, capped at 1); A12 = P(a > b) + 0.5 P(a = b). "
        f"A12 CI: {o.confidence:.0%} bootstrap percentile interval, each group's runs resampled "
        "independently; seeds: the runs per condition a significant result would need at the "
        "observed A12 (Noether's formula, power 0.8), where it is not significant."
        .replace("%", " %") + shrank
    ]
    for measure, desc in MEASURES.items():
        cm = c[c["measure"] == measure].assign(
            a=lambda d: d["a"].map(label), b=lambda d: d["b"].map(label),
            a12_ci=lambda d: [fmt_interval(lo, hi, 2) for lo, hi in
                              zip(d["A12_ci_low"], d["A12_ci_high"], strict=True)],
            seeds=lambda d: d["seeds_needed"].map(_seeds))
        if cm.empty:
            continue
        parts.append(f"\n**{desc}**\n")
        parts.append(md_table(cm, [
            ("robot", "robot"), ("a", "a"), ("b", "b"), ("n_a", "n a"), ("n_b", "n b"),
            ("mean_a", "mean a"), ("mean_b", "mean b"), ("U", "U"), ("p", "p"),
            ("family_size", "family"), ("p_bonferroni", "p (Bonferroni)"), ("A12", "A12"),
            ("significant", "significant"), ("a12_ci", "A12 CI"), ("seeds", "seeds"),
        ]))
    return "\n".join(parts)


def _figures_md(ctx: Context, figures: list[FigureResult], out: Path) -> list[str]:
    lines = ["## Figures", ""]
    missing = [f for f in figures if f.missing]
    if missing:
        lines.append("Missing figures:")
        lines += [f"- **{f.title}** is not produced: {f.missing}" for f in missing]
        lines.append("")
    for f in figures:
        if f.missing:
            continue
        lines.append(f"### {f.title}")
        lines.append("")
        pngs = [p for p in f.paths if p.suffix == ".png"]
        for p in pngs:
            lines.append(f"![{f.title}]({_rel(p, out)})")
        lines.append("")
        if f.caption:
            lines.append(f"*{f.caption}*")
            lines.append("")
        others = [p for p in f.paths if p.suffix != ".png"]
        if others:
            lines.append("Files: " + ", ".join(f"[{p.name}]({_rel(p, out)})" for p in others))
            lines.append("")
        if f.notes:
            lines.append("Not shown in this figure: " + "; ".join(f.notes) + ".")
            lines.append("")
    return lines


def _rel(path: Path, out: Path) -> str:
    try:
        return path.resolve().relative_to(out.resolve()).as_posix()
    except ValueError:
        return path.as_posix()


def _method_md(ctx: Context) -> list[str]:
    o = ctx.options
    level = f"{o.confidence:.0%}".replace("%", " %")
    planned = stats.families(ctx.final, o.compare)
    families = {r: planned[r] for r in sorted(planned, key=robot_sort_key)}
    spacing = (
        f"every {o.grid_step:g} steps" if o.grid_step else f"{o.grid_points} evenly spaced points"
    )
    grids = ", ".join(
        f"{robot} ends at {fmt_steps(g[-1])} steps ({len(g)} points)"
        for robot, g in sorted(ctx.grids.items(), key=lambda kv: robot_sort_key(kv[0]))
    )
    milestone = ([f"- Milestone: every run as it stood when it finished {o.budget:,.0f} steps, "
                  "also if it has been extended since (its rows up to that generation, the "
                  "re-test made then, from `final_history.json`); runs that had not finished it "
                  "are left out."] if o.budget is not None else [])
    if o.seeds is not None:
        milestone.append(f"- Seeds: only {_seed_ranges(o.seeds)} (`--seeds`); runs of other "
                         "seeds are listed as excluded.")
    return [
        "## Method",
        "",
        *milestone,
        f"- Runs: {'all identified runs (finished, unfinished and failed)' if o.include_unfinished else 'finished runs only (provenance status `finished` and `final.json` present)'}.",  # noqa: E501
        f"- Step grid: per robot, {spacing} up to the robot's budget ({grids or 'no data'}). "
        "Each grid point takes the run's last `best_post_eval` at or before it; points before "
        "a run's first generation or past its last one are missing, never extrapolated. "
        "Variation records are averaged within each grid interval.",
        f"- Curves: mean across runs at each grid point and its {o.confidence:.0%} CI from "
        f"`scipy.stats.bootstrap` (BCa, {o.curve_resamples:,} resamples per grid point, "
        "vectorised over the grid, percentile where BCa is undefined, the value itself when all "
        "runs agree, no CI with fewer than 2 runs).".replace("%", " %"),
        f"- Final performance: the paper's measure is `best_post_eval` of a run's last "
        f"generation (the one that spends the budget); the unbiased one is the mean return of "
        f"`final.json` (the best individual re-tested on fresh episodes). Group CIs: BCa, "
        f"{o.resamples:,} resamples.",
        f"- Tests: two-sided Mann–Whitney U (`scipy.stats.mannwhitneyu`), U of the first group; "
        f"Bonferroni over the family of comparisons made for a robot on one measure (p × family "
        f"size, capped at 1); significance at α = {o.alpha:g} after correction; effect size "
        "Vargha–Delaney A12 = P(a > b) + 0.5 P(a = b).",
        "- Comparisons, each robot's Bonferroni family ("
        + ("chosen with `--compare`" if o.compare is not None else "the paper's for its "
           "robots, every pair of the conditions of another robot, and a condition the paper "
           "does not have against each other condition")
        + "): " + ("; ".join(f"{robot}: " + ", ".join(f"{label(a)} vs {label(b)}" for a, b in pairs)
                            for robot, pairs in families.items()) or "none") + ".",
        f"- Robust aggregates (descriptive; no verdict depends on them): the interquartile mean "
        f"(25 % trimmed at each end) with its {level} stratified-bootstrap percentile CI, and "
        f"A12's {level} bootstrap percentile CI, each group's runs resampled independently "
        f"(rliable's definitions), {o.resamples:,} resamples; seeds needed: Noether's formula "
        "at the observed A12, α / family size, power 0.8.",
        f"- Random seed of every bootstrap: {o.seed} (each group draws from its own stream "
        "derived from the seed and the group's name, so results don't depend on order).",
    ]


def _claims_md(ctx: Context) -> list[str]:
    table = claims_table(ctx)
    if table.empty:
        return []
    o = ctx.options
    table = table.assign(
        seeds=table["seeds_needed"].map(_seeds),
        a12_ci=[fmt_interval(lo, hi, 2) for lo, hi in
                zip(table["A12_ci_low"], table["A12_ci_high"], strict=True)],
        iqms=[f"{fmt_num(a)} vs {fmt_num(b)}" if np.isfinite(a) and np.isfinite(b) else ""
              for a, b in zip(table["iqm_a"], table["iqm_b"], strict=True)])
    return ["## The paper's claims", "",
            "Each claim against this analysis, by the rules in `analysis/claims.py`; *seeds* is "
            "the runs per condition a significant result would need at the observed effect "
            "(Noether's formula, power 0.8). "
            f"Beside the verdict, never deciding it: A12's {o.confidence:.0%} bootstrap CI and "
            "the two groups' interquartile means.".replace("%", " %"), "",
            md_table(table, [("claim", "claim"), ("figure", "figure"),
                             ("observed", "observed"), ("verdict", "verdict"),
                             ("seeds", "seeds"), ("a12_ci", "A12 CI"), ("iqms", "IQMs")]), ""]


def write_report(ctx: Context, figures: list[FigureResult], out: Path) -> Path:
    """Write every table and `report.md` into `out`; returns the report's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tables = _write_tables(ctx, out)
    o = ctx.options
    sel = ctx.selection
    lines = ["# coevolve: analysis report", ""]
    lines.append("Sweeps: " + ", ".join(f"`{p}`" for p in ctx.data.sources) + ".")
    lines.append("")

    # runs
    lines += ["## Runs", ""]
    counts = run_counts(ctx)
    if counts.empty:
        found = len(ctx.data.runs)
        lines += [
            f"**No identifiable runs**: {found} run directories found, none with a robot and "
            "condition (see below)." if found else "**No runs found** under the given directories.",
            "",
        ]
    else:
        lines += [md_table(counts), ""]
    if not o.include_unfinished:
        lines += [
            "Statistics and figures use finished runs only; unfinished and failed runs are "
            "listed below (`--include-unfinished` includes them).",
            "",
        ]
    if len(sel.excluded):
        lines += ["### Excluded runs", ""]
        ex = sel.excluded.assign(condition=lambda d: d["condition"].map(
            lambda c: label(c) if isinstance(c, str) else c))
        lines += [md_table(ex, [("robot", "robot"), ("condition", "condition"), ("seed", "seed"),
                                ("status", "status"), ("reason", "reason"), ("path", "path")]), ""]
    if o.include_unfinished:
        odd = sel.included[sel.included["status"] != FINISHED]
        if len(odd):
            lines += ["### Included although not finished", ""]
            lines += [md_table(odd, [("robot", "robot"), ("condition", "condition"),
                                     ("seed", "seed"), ("status", "status"),
                                     ("reason", "reason"), ("path", "path")]), ""]
    warnings = sel.warnings + ctx.data.problems + ctx.not_compared
    lines += ["## Warnings", ""]
    lines += [f"- {w}" for w in warnings] if warnings else ["None."]
    lines.append("")

    lines += _figures_md(ctx, figures, out)

    lines += ["## Statistics", ""]
    for measure, desc in MEASURES.items():
        cm = ctx.comparisons[ctx.comparisons["measure"] == measure]
        if cm.empty:
            continue
        lines += [f"### Tests on the {desc}", ""]
        for robot, g in cm.groupby("robot", sort=False):
            lines.append(f"{robot_label(str(robot))}:")
            lines.append("")
            lines += [f"- {sentence(r, o.alpha)}" for _, r in g.iterrows()]
            lines.append("")
    lines += [_groups_md(ctx), "", _comparisons_md(ctx), ""]
    lines += _claims_md(ctx)
    lines += [
        "Tables: " + ", ".join(f"[{p.name}]({p.name})" for p in tables.values()) + ".",
        "",
    ]
    lines += _method_md(ctx)
    lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
