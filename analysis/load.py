"""Find run directories and load them into tidy DataFrames.

Reads only the run-directory contract (`docs/run-directory.md`), through its validating readers
(`coevolve.rundir`). Every run found is kept in the inventory with its status, so the report can say
what was excluded and why; `select` decides which runs enter the statistics. A run with a damaged
file, or whose config, provenance and directory name disagree on what it is, is never used.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coevolve import rundir

FINISHED, FAILED, UNFINISHED = rundir.FINISHED, rundir.FAILED, rundir.UNFINISHED

#: Per-run columns of the inventory (config columns follow them).
RUN_COLUMNS = [
    "run_id", "robot", "condition", "seed", "status", "error", "reason", "problem", "path",
    "commit", "dirty", "budget_steps", "steps_done", "n_generations", "first_steps", "last_steps",
    "wall_seconds", "final_best_post_eval", "final_retest", "final_retest_std", "final_episodes",
    "has_variation", "best_dir",
]
#: Identity columns copied onto every row of the per-generation and variation tables.
KEY_COLUMNS = ["run_id", "robot", "condition", "seed", "status"]

@dataclass
class Dataset:
    """Everything found under the sweep directories.

    `runs` has one row per run (status, provenance, final measures, flattened config as dotted
    columns); `generations` and `variation` are tidy (one row per run and generation / variation
    record) and carry the identity columns and the config columns; `problems` are per-file reading
    problems worth reporting.
    """

    runs: pd.DataFrame
    generations: pd.DataFrame
    variation: pd.DataFrame
    config_columns: list[str]
    problems: list[str] = field(default_factory=list)
    sources: list[Path] = field(default_factory=list)


def find_run_dirs(dirs: rundir.Dirs) -> list[Path]:
    """Every run directory under `dirs` (`coevolve.rundir.find_runs`)."""
    return rundir.find_runs(dirs)


def _hashable(value: Any) -> Any:
    """A config value as a column keeps it: lists as JSON text, so columns stay hashable."""
    return json.dumps(value, default=str) if isinstance(value, list | tuple) else value


def at_milestone(milestone: float, run: rundir.RunSummary, done: dict[str, Any] | None,
                 gens: pd.DataFrame | None, var: pd.DataFrame | None):
    """The run as it stood when it finished the budget `milestone` (`done`: the re-test made
    then), even if it has been extended since (its rows up to then never change:
    docs/running.md): (status, reason, the re-test, the rows up to then, the variation records
    up to then). A run that had not finished the milestone is cut at it: its rows past the
    milestone are not the run as it stood then."""
    def upto(table: pd.DataFrame | None, steps: float) -> pd.DataFrame | None:
        return None if table is None else table[table["steps"] <= steps].reset_index(drop=True)

    if done is None:
        return (UNFINISHED, f"not finished at the {milestone:,.0f}-step milestone "
                f"({run.progress})", None, upto(gens, milestone), upto(var, milestone))
    return FINISHED, None, done, upto(gens, done["steps"]), upto(var, done["steps"])


def read_run(path: Path, run_id: int, problems: list[str], milestone: float | None = None):
    """One run → (inventory row, flat config, generations frame or None, variation or None).

    `problems` gets a line for each damaged file and for each disagreement between the config,
    provenance and the directory name; the row's `problem` says why the run cannot be used.
    `milestone`: the run as it stood when it finished that budget (`at_milestone`)."""
    run = rundir.run_summary(path)
    own = list(run.problems)
    read = rundir.reading(path, own)
    var = read(rundir.read_variation)
    own += [f"{path}: {d}; left out (which is it?)" for d in run.disagreements]
    prov, final, gens, budget = run.provenance, run.final, run.generations, run.budget
    # the columns are the config as the run resolved it (provenance's copy): a saved config may
    # hold interpolations only the run could resolve, e.g. workers = ${coevolve_cores:}
    cfg = rundir.flatten(run.config, leaf=_hashable)
    status, reason, error = run.state, run.reason, run.error
    best_dir: Path | None = path
    if milestone is not None and prov:
        done = read(lambda p: rundir.final_at(p, milestone))
        status, reason, final, gens, var = at_milestone(milestone, run, done, gens, var)
        error, budget = None, milestone
        best_dir = read(lambda p: rundir.best_dir_at(p, milestone))

    if gens is not None and (not len(gens) or "best_post_eval" not in gens.columns):
        gens = None
    problems += own
    steps_done = prov.get("steps_done")
    if milestone is not None:  # as it stood at the milestone
        steps_done = (final or {}).get("steps") or (0 if gens is None
                                                    else int(gens["steps"].iloc[-1]))
    if gens is None and status == FINISHED and not own:
        problems.append(f"{path}: finished but has no generations.csv rows")

    row: dict[str, Any] = {
        "run_id": run_id,
        "robot": run.robot,
        "condition": run.condition,
        "seed": run.seed,
        "status": status,
        "error": error,
        "reason": reason,
        "problem": "; ".join(own) or None,
        "path": str(path),
        "commit": run.commit,
        "dirty": run.dirty,
        "budget_steps": None if budget is None else float(budget),
        "steps_done": steps_done,
        "n_generations": 0 if gens is None else len(gens),
        "first_steps": np.nan if gens is None else float(gens["steps"].iloc[0]),
        "last_steps": np.nan if gens is None else float(gens["steps"].iloc[-1]),
        "wall_seconds": (np.nan if gens is None or "wall_time" not in gens.columns
                         else _as_float(gens["wall_time"].iloc[-1])),
        "final_best_post_eval": np.nan if gens is None else float(gens["best_post_eval"].iloc[-1]),
        "final_retest": _as_float((final or {}).get("mean")),
        "final_retest_std": _as_float((final or {}).get("std")),
        "final_episodes": (final or {}).get("episodes"),
        "has_variation": var is not None and len(var) > 0,
        "best_dir": None if best_dir is None else str(best_dir),  # its best.npz, best_body.json
    }
    return row, cfg, gens, var


class LaterBest(ValueError):
    """best.npz holds a later best individual than the rows analysed: a milestone of a run
    extended before its best individual of then was kept."""


def analysed_best(row: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """The best individual of the rows a run's row analyses: best.npz of its `best_dir` (the
    run's own, or the milestone's kept copy), None when the run has none. Raises
    rundir.RunDirError when it is damaged, LaterBest when it is not the rows' best."""
    best = rundir.read_best(Path(row["best_dir"] or row["path"]))
    if best is not None and float(best["post_eval"]) != float(row["final_best_post_eval"]):
        raise LaterBest(f"{row['path']}: best.npz is a later best individual (post-evaluation "
                        f"{float(best['post_eval']):.4g}) than the rows analysed "
                        f"({float(row['final_best_post_eval']):.4g})")
    return best


def _as_float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return np.nan


def _tidy(frames: list[tuple[int, pd.DataFrame]], runs: pd.DataFrame, extra: list[str]):
    """Stack per-run frames and copy identity + config columns onto every row (by position)."""
    if not frames:
        return pd.DataFrame(columns=KEY_COLUMNS + extra)
    body = pd.concat([f for _, f in frames], ignore_index=True)
    lengths = np.array([len(f) for _, f in frames])
    pos = runs.index.get_indexer([rid for rid, _ in frames])
    take = np.repeat(pos, lengths)
    keys = runs.iloc[take][KEY_COLUMNS + extra].reset_index(drop=True)
    body = body.drop(columns=[c for c in body.columns if c in keys.columns])
    return pd.concat([keys[KEY_COLUMNS], body, keys[extra]], axis=1)


def load(dirs: rundir.Dirs, milestone: float | None = None) -> Dataset:
    """Load every run under `dirs` (a directory, or a list of them; all statuses: use `select`
    for the statistics' subset); with `milestone`, each run as it stood when it finished that
    budget."""
    dirs = rundir.as_dirs(dirs)
    problems: list[str] = []
    rows, cfgs, gen_frames, var_frames = [], [], [], []
    for run_id, path in enumerate(find_run_dirs(dirs)):
        row, cfg, gens, var = read_run(path, run_id, problems, milestone)
        rows.append(row)
        cfgs.append(cfg)
        if gens is not None:
            gen_frames.append((run_id, gens))
        if var is not None and len(var):
            var_frames.append((run_id, var))

    # `seed` is the config's own seed, already the identity column of that name
    config_columns = sorted({k for c in cfgs for k in c} - {"seed"})
    renamed = {k: (f"config.{k}" if k in RUN_COLUMNS else k) for k in config_columns}
    runs = pd.DataFrame(rows, columns=RUN_COLUMNS)
    if rows:
        cfg_df = pd.DataFrame(cfgs, columns=config_columns).rename(columns=renamed)
        runs = pd.concat([runs, cfg_df], axis=1)
    runs["seed"] = runs["seed"].astype("Int64")
    runs = runs.sort_values(["robot", "condition", "seed", "path"], na_position="last")
    runs = runs.set_index("run_id", drop=False).rename_axis(None)
    config_cols = [renamed[k] for k in config_columns if renamed[k] not in KEY_COLUMNS]
    return Dataset(
        runs=runs,
        generations=_tidy(gen_frames, runs, config_cols),
        variation=_tidy(var_frames, runs, []),
        config_columns=config_cols,
        problems=problems,
        sources=dirs,
    )


@dataclass
class Selection:
    """The runs that enter the statistics, the ones left out, and the warnings about the former."""

    included: pd.DataFrame
    excluded: pd.DataFrame
    warnings: list[str]
    include_unfinished: bool


def parse_seeds(text: str) -> tuple[int, ...]:
    """`0-9`, `0,2,5-7` -> the seeds, ascending (the --seeds option of analysis and its
    showcase); anything else is one clear error."""
    seeds: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi if sep else lo)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: seeds are non-negative integers and ranges, e.g. 0-9 or 0,2,5-7"
            ) from None
        if first < 0 or last < first:
            raise argparse.ArgumentTypeError(f"{part.strip()!r}: a range runs from a seed >= 0 "
                                             "up to a larger one, e.g. 0-9")
        seeds.update(range(first, last + 1))
    return tuple(sorted(seeds))


SEED_NOT_CHOSEN = "seed not among the analysed seeds (--seeds)"  # runs.csv's reason for them


def select(data: Dataset, include_unfinished: bool = False,
           seeds: Collection[int] | None = None) -> Selection:
    """Finished runs only by default; with `include_unfinished`, failed and unfinished runs too;
    with `seeds`, only runs of those seeds (a milestone of a study that added seeds later).

    Runs whose robot or condition cannot be identified, or with a problem (a damaged file, a
    config, provenance and directory name that disagree), are always left out. Warnings cover what
    would silently bias a comparison: a seed counted twice, runs from different code versions or
    a dirty work tree in one group, different budgets in one group.
    """
    runs = data.runs
    known = runs["robot"].notna() & runs["condition"].notna()
    sound = runs["problem"].isna()
    chosen = runs["seed"].isin(list(seeds)) if seeds is not None else pd.Series(True, runs.index)
    keep = known & sound & chosen & (runs["status"].eq(FINISHED) | include_unfinished)
    included, excluded = runs[keep], runs[~keep].copy()
    excluded.loc[~chosen[~keep], "reason"] = SEED_NOT_CHOSEN
    excluded.loc[~known[~keep], "reason"] = "robot or condition unknown (no config/provenance)"
    damaged = ~sound[~keep]
    excluded.loc[damaged, "reason"] = excluded.loc[damaged, "problem"]
    return Selection(included, excluded, group_warnings(included), include_unfinished)


def group_warnings(runs: pd.DataFrame) -> list[str]:
    """Warnings about each (robot, condition) group of `runs`."""
    out: list[str] = []
    for (robot, condition), g in runs.groupby(["robot", "condition"], sort=True):
        name = f"{robot}/{condition}"
        seeds = g["seed"].dropna()
        dup = seeds[seeds.duplicated(keep=False)]
        for s in sorted(set(dup)):
            paths = ", ".join(g.loc[g["seed"] == s, "path"])
            out.append(f"{name}: seed {s} appears in {int((dup == s).sum())} runs ({paths})")
        mixed = rundir.versions_warning(g["commit"])  # the commit each run started under
        if mixed:
            out.append(f"{name}: {mixed}")
        n_dirty = int(g["dirty"].eq(True).sum())
        if n_dirty:
            out.append(f"{name}: {n_dirty} of {len(g)} runs were made from a dirty work tree")
        budgets = g["budget_steps"].dropna().unique()
        if len(budgets) > 1:
            shown = ", ".join(f"{b:.4g}" for b in sorted(budgets))
            out.append(f"{name}: runs have different budgets ({shown} steps)")
    seeding = runs["seeding"] if "seeding" in runs else pd.Series("paired", index=runs.index)
    for robot, paired in runs[seeding.fillna("paired").ne("independent")].groupby("robot"):
        out.append(f"{robot}: {len(paired)} runs share their seeds' random draws across "
                   "conditions (seeding=paired, or made before seeding existed); the tests "
                   "treat the conditions as independent samples")
    return out
