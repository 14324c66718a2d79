"""Find run directories and load them into tidy DataFrames.

Reads only the run-directory contract (`docs/run-directory.md`). Every run found is kept in the
inventory with its status, so the report can say what was excluded and why; `select` decides which
runs enter the statistics.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

RUN_MARKERS = ("generations.csv", "provenance.json")
FINISHED, FAILED, UNFINISHED = "finished", "failed", "unfinished"

#: Per-run columns of the inventory (config columns follow them).
RUN_COLUMNS = [
    "run_id", "robot", "condition", "seed", "status", "error", "reason", "path",
    "commit", "dirty", "budget_steps", "steps_done", "n_generations", "first_steps", "last_steps",
    "final_best_post_eval", "final_retest", "final_retest_std", "final_episodes", "has_variation",
]
#: Identity columns copied onto every row of the per-generation and variation tables.
KEY_COLUMNS = ["run_id", "robot", "condition", "seed", "status"]

try:  # the C loader is ~10x faster; fall back silently where libyaml is missing
    _YamlLoader: Any = yaml.CSafeLoader
except AttributeError:  # pragma: no cover
    _YamlLoader = yaml.SafeLoader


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


def find_run_dirs(dirs: Iterable[str | Path]) -> list[Path]:
    """Every directory under `dirs` holding `generations.csv` or `provenance.json`.

    Recursive, because sweeps nest (`<sweep>/<robot>/<condition>/seed_<n>`) and single runs don't;
    hidden directories (`.hydra`) are skipped and a run's own subdirectories are not searched.
    The same run reached twice (overlapping arguments) is listed once.
    """
    seen: set[Path] = set()
    found: list[Path] = []
    for top in dirs:
        top = Path(top)
        if not top.is_dir():
            raise FileNotFoundError(f"sweep directory {top} does not exist or is not a directory")
        for root, subdirs, files in os.walk(top):
            subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
            if any(marker in files for marker in RUN_MARKERS):
                resolved = Path(root).resolve()
                if resolved not in seen:
                    seen.add(resolved)
                    found.append(Path(root))
                subdirs[:] = []
    return found


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested config → {"es.sigma": 0.02, ...}; lists become JSON text so columns stay hashable."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(value, default=str)
        else:
            out[name] = value
    return out


def _read_json(path: Path, problems: list[str]) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        problems.append(f"{path}: unreadable JSON ({exc})")
        return None
    return data if isinstance(data, dict) else None


def _read_config(path: Path, problems: list[str]) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        text = path.read_text()
        cfg = yaml.load(text, Loader=_YamlLoader) or {}
        if "${" in text:  # Hydra may store interpolations; resolve what can be resolved
            try:
                from omegaconf import OmegaConf

                cfg = OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)
            except Exception:  # noqa: BLE001 - unresolvable (e.g. ${hydra:...}): keep raw text
                pass
    except (OSError, yaml.YAMLError) as exc:
        problems.append(f"{path}: unreadable YAML ({exc})")
        return {}
    return cfg if isinstance(cfg, dict) else {}


def _read_csv(path: Path, problems: list[str], required: tuple[str, ...]) -> pd.DataFrame | None:
    """Read a CSV that is flushed as a run goes: a last line without newline is a partial write."""
    if not path.exists():
        return None
    try:
        raw = path.read_bytes()
        if raw and not raw.endswith(b"\n"):
            raw = raw[: raw.rfind(b"\n") + 1]
        if not raw.strip():
            return None
        from io import BytesIO

        df = pd.read_csv(BytesIO(raw))
    except (OSError, ValueError) as exc:
        problems.append(f"{path}: unreadable CSV ({exc})")
        return None
    missing = [c for c in required if c not in df.columns]
    if missing:
        problems.append(f"{path}: missing columns {missing}")
        return None
    for col in df.columns:
        if not pd.api.types.is_numeric_dtype(df[col]):
            df[col] = pd.to_numeric(df[col], errors="coerce")
    df = df.dropna(subset=list(required))
    return df


def _seed_from_path(path: Path) -> int | None:
    m = re.fullmatch(r"seed[_=-]?(\d+)", path.name)
    return int(m.group(1)) if m else None


def read_run(path: Path, run_id: int, problems: list[str]):
    """One run → (inventory row, flat config, generations frame or None, variation or None)."""
    prov = _read_json(path / "provenance.json", problems) or {}
    cfg = flatten(_read_config(path / ".hydra" / "config.yaml", problems))
    final = _read_json(path / "final.json", problems)

    robot = cfg.get("robot.name", prov.get("robot"))
    condition = cfg.get("condition.name", prov.get("condition"))
    seed = cfg.get("seed", prov.get("seed", _seed_from_path(path)))
    budget = cfg.get("budget.steps", prov.get("budget_steps"))

    state = prov.get("status")
    error = None
    if state == FAILED:
        status, error = FAILED, str(prov.get("error") or "unknown error (no message recorded)")
        reason = f"failed: {error}"
    elif state == FINISHED and final is not None:
        status, reason = FINISHED, None
    else:
        status = UNFINISHED
        if not prov:
            reason = "no provenance.json"
        elif state == FINISHED:
            reason = "provenance says finished but final.json is missing"
        else:
            reason = f"status {state!r}, {prov.get('steps_done', '?')} of {budget} steps"

    gens = _read_csv(path / "generations.csv", problems, ("steps", "best_post_eval"))
    if gens is not None and len(gens):
        if "generation" in gens.columns:  # a resumed run may repeat a generation: keep the last
            gens = gens.drop_duplicates("generation", keep="last").sort_values("generation")
        gens = gens.sort_values("steps", kind="stable").reset_index(drop=True)
    elif gens is not None:
        gens = None
    if gens is None and status == FINISHED:
        problems.append(f"{path}: finished but has no generations.csv rows")
    var = _read_csv(path / "variation.csv", problems, ("steps",))
    if var is not None:
        var = var.sort_values("steps", kind="stable").reset_index(drop=True)

    git = prov.get("git") or {}
    row: dict[str, Any] = {
        "run_id": run_id,
        "robot": None if robot is None else str(robot),
        "condition": None if condition is None else str(condition),
        "seed": None if seed is None else int(seed),
        "status": status,
        "error": error,
        "reason": reason,
        "path": str(path),
        "commit": git.get("commit"),
        "dirty": git.get("dirty"),
        "budget_steps": None if budget is None else float(budget),
        "steps_done": prov.get("steps_done"),
        "n_generations": 0 if gens is None else len(gens),
        "first_steps": np.nan if gens is None else float(gens["steps"].iloc[0]),
        "last_steps": np.nan if gens is None else float(gens["steps"].iloc[-1]),
        "final_best_post_eval": np.nan if gens is None else float(gens["best_post_eval"].iloc[-1]),
        "final_retest": _as_float((final or {}).get("mean")),
        "final_retest_std": _as_float((final or {}).get("std")),
        "final_episodes": (final or {}).get("episodes"),
        "has_variation": var is not None and len(var) > 0,
    }
    return row, cfg, gens, var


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


def load(dirs: Iterable[str | Path]) -> Dataset:
    """Load every run under `dirs` (all statuses; use `select` for the statistics' subset)."""
    dirs = [Path(d) for d in dirs]
    problems: list[str] = []
    rows, cfgs, gen_frames, var_frames = [], [], [], []
    for run_id, path in enumerate(find_run_dirs(dirs)):
        row, cfg, gens, var = read_run(path, run_id, problems)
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


def select(data: Dataset, include_unfinished: bool = False) -> Selection:
    """Finished runs only by default; with `include_unfinished`, failed and unfinished runs too.

    Runs whose robot or condition cannot be identified are always left out. Warnings cover what
    would silently bias a comparison: a seed counted twice, runs from different code versions or
    a dirty work tree in one group, different budgets in one group.
    """
    runs = data.runs
    known = runs["robot"].notna() & runs["condition"].notna()
    keep = known & (runs["status"].eq(FINISHED) | include_unfinished)
    included, excluded = runs[keep], runs[~keep].copy()
    excluded.loc[~known[~keep], "reason"] = "robot or condition unknown (no config/provenance)"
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
        commits = g["commit"].fillna("unknown").astype(str)
        if commits.nunique() > 1:
            counts = ", ".join(f"{c[:10]} ×{n}" for c, n in commits.value_counts().items())
            out.append(f"{name}: runs come from {commits.nunique()} code versions ({counts})")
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
