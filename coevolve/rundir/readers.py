"""The run directory's records, read and checked: provenance.json, the saved config, final.json
and its history, best.npz and best_body.json, the checkpoints, a milestone's best.

Each reader returns data that satisfies the contract, None when the file does not exist, or
raises `RunDirError`, whose message is one line: the file, what is wrong with it, and what to do.
So a damaged file is diagnosed once, the same way, for every reader.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from coevolve.rundir.names import (
    BEST,
    BEST_BODY,
    BEST_KEYS,
    CHECKPOINT,
    CONFIG,
    FINAL,
    FINAL_HISTORY,
    FRESH_START,
    PREVIOUS_CHECKPOINT,
    PROVENANCE,
    RUN_STATES,
    RunDirError,
    milestone_dir,
)

log = logging.getLogger("coevolve")


def read_text(path: Path, way_out: str) -> str | None:
    """A file's text, or None when it does not exist."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        raise RunDirError(path, f"unreadable ({err})", way_out) from None


def read_json(path: Path, way_out: str = FRESH_START) -> Any | None:
    """A JSON file of the contract, or None when it does not exist."""
    text = read_text(path, way_out)
    if text is None:
        return None
    try:
        return json.loads(text)
    except ValueError as err:
        raise RunDirError(path, f"not valid JSON ({err})", way_out) from None


def _object(path: Path, data: Any, way_out: str) -> dict[str, Any] | None:
    if data is not None and not isinstance(data, dict):
        raise RunDirError(path, f"holds a {type(data).__name__}, not an object", way_out)
    return data


def read_provenance(run_dir: Path) -> dict[str, Any] | None:
    """provenance.json (None when absent)."""
    path = Path(run_dir) / PROVENANCE
    way_out = ("it is the run's record: restore it from a copy, or " + FRESH_START)
    prov = _object(path, read_json(path, way_out), way_out)
    if prov is not None and prov.get("status") not in RUN_STATES:
        raise RunDirError(path, f"status {prov.get('status')!r} is not one of "
                          + ", ".join(RUN_STATES), way_out)
    return prov


def read_yaml(path: Path, way_out: str) -> Any | None:
    """A YAML file of the contract (or of a sweep directory), or None when it does not exist."""
    import yaml

    text = read_text(path, way_out)
    if text is None:
        return None
    try:
        return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise RunDirError(path, f"unreadable YAML ({first})", way_out) from None


def read_config(run_dir: Path) -> dict[str, Any] | None:
    """.hydra/config.yaml as plain values, interpolations resolved where they can be (None when
    absent)."""
    path = Path(run_dir) / CONFIG
    way_out = ("restore it (provenance.json holds the run's config; an unfinished run's own "
               "command rewrites it when it resumes)")
    cfg = read_yaml(path, way_out)
    if cfg is None:
        return None
    if not isinstance(cfg, dict):
        raise RunDirError(path, f"holds a {type(cfg).__name__}, not a config", way_out)
    if _has_interpolation(cfg):  # Hydra may store interpolations; resolve what can be resolved
        from omegaconf import OmegaConf

        with contextlib.suppress(Exception):  # e.g. ${hydra:...}: keep the raw text
            cfg = OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)
    return cfg


def _has_interpolation(node: Any) -> bool:
    if isinstance(node, dict):
        return any(_has_interpolation(v) for v in node.values())
    if isinstance(node, list):
        return any(_has_interpolation(v) for v in node)
    return isinstance(node, str) and "${" in node


# config keys added after runs were first recorded, with the value every run recorded before them
# ran with (es.name: the optimiser; OpenAI-ES was the only one), so an old run's config reads as
# today's and a resume compares like with like
ADDED_KEYS: dict[str, Any] = {"es.name": "openai_es"}


def completed(cfg: dict[str, Any]) -> dict[str, Any]:
    """`cfg` with the ADDED_KEYS it lacks, at the value it ran with (a copy where it changes)."""
    out = cfg
    for dotted, value in ADDED_KEYS.items():
        *parents, key = dotted.split(".")
        node: Any = out
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and key not in node:
            out = _with(out, [*parents, key], value)
    return out


def _with(node: dict[str, Any], path: list[str], value: Any) -> dict[str, Any]:
    head, *rest = path
    return {**node, head: _with(node[head], rest, value) if rest else value}


def resolved_config(prov: dict[str, Any] | None,
                    saved: dict[str, Any] | None) -> dict[str, Any] | None:
    """The config as the run resolved it: provenance.json's copy, else .hydra/config.yaml's (a
    saved config may hold interpolations only the run could resolve, e.g. workers =
    ${coevolve_cores:}), with the keys added since it was recorded (ADDED_KEYS)."""
    cfg = (prov or {}).get("config") or saved
    return completed(cfg) if isinstance(cfg, dict) else cfg


def run_config(run_dir: Path) -> dict[str, Any] | None:
    """The run's resolved config (`resolved_config`); .hydra/config.yaml is read only when
    provenance.json has no copy."""
    return resolved_config(read_provenance(run_dir), None) or read_config(run_dir)


def _finite(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def read_final(run_dir: Path) -> dict[str, Any] | None:
    """final.json (None when absent): its mean, std and returns are finite numbers."""
    path = Path(run_dir) / FINAL
    way_out = ("delete it and run the same command again to re-test the best individual "
               "(or leave the run out)")
    final = _object(path, read_json(path, way_out), way_out)
    if final is None:
        return None
    returns = final.get("returns")
    if not isinstance(returns, list):
        raise RunDirError(path, "has no list of returns", way_out)
    for key in ("mean", "std"):
        if not _finite(final.get(key)):
            raise RunDirError(path, f"{key} is {final.get(key)!r}, not a finite number", way_out)
    bad = [r for r in returns if not _finite(r)]
    if bad:
        raise RunDirError(path, f"{len(bad)} of its {len(returns)} returns are not finite "
                          f"numbers ({bad[0]!r})", way_out)
    return final


def read_final_history(run_dir: Path) -> list[dict[str, Any]]:
    """final_history.json: the re-tests at earlier budgets, oldest first ([] when absent)."""
    path = Path(run_dir) / FINAL_HISTORY
    history = read_json(path)
    if history is None:
        return []
    if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
        raise RunDirError(path, "is not a list of final.json records", FRESH_START)
    return history


def _npz_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of an .npz, read in full (a truncated member fails here, not later)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: np.array(z[k]) for k in z.files}


_NPZ_ERRORS = (OSError, ValueError, EOFError, KeyError, IndexError, TypeError, RuntimeError,
               zipfile.BadZipFile, zipfile.LargeZipFile)


def _why(err: BaseException) -> str:
    """An exception in a few words: its type and the first sentence of its message."""
    first = str(err).split(". ")[0].splitlines()[0] if str(err) else ""
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


def read_best(run_dir: Path) -> dict[str, np.ndarray] | None:
    """best.npz's arrays (None when absent)."""
    path = Path(run_dir) / BEST
    if not path.exists():
        return None
    way_out = ("run the same command again: a resumed run rewrites it from its checkpoint "
               "(a finished one: restore it from a copy)")
    try:
        arrays = _npz_arrays(path)
    except _NPZ_ERRORS as err:
        raise RunDirError(path, f"damaged ({_why(err)})", way_out) from None
    missing = [k for k in BEST_KEYS if k not in arrays]
    if missing:
        raise RunDirError(path, f"has no {', '.join(missing)}", way_out)
    return arrays


def read_best_body(run_dir: Path) -> dict[str, Any] | None:
    """best_body.json (None when absent)."""
    path = Path(run_dir) / BEST_BODY
    return _object(path, read_json(path), FRESH_START)


# ------------------------------------------------------------------------------- milestones
def final_at(run_dir: Path, budget: float) -> dict[str, Any] | None:
    """The re-test a run made when it finished `budget` (final.json, or the entry of
    final_history.json once it has been extended), or None."""
    final = read_final(run_dir)
    done = [f for f in [*read_final_history(run_dir), *([final] if final else [])]
            if f.get("budget_steps") == budget]
    return done[-1] if done else None


def best_dir_at(run_dir: Path, budget: float) -> Path | None:
    """The directory whose best.npz and best_body.json are the best individual as of `budget`:
    the run's own while final.json is that budget's, else the kept milestone copy (None when
    the run was extended before copies were kept)."""
    final = read_final(run_dir)
    if final is not None and final.get("budget_steps") == budget:
        return Path(run_dir)
    kept = milestone_dir(run_dir, budget)
    return kept if (kept / BEST).exists() else None


T = TypeVar("T")


def has_checkpoint(run_dir: Path) -> bool:
    return any((Path(run_dir) / n).exists() for n in (CHECKPOINT, PREVIOUS_CHECKPOINT))


def read_checkpoint(run_dir: Path, restore: Callable[[dict[str, np.ndarray]], T]) -> T | None:
    """`restore` of the newest checkpoint that loads (None when there is none): a damaged
    CHECKPOINT falls back, with a warning, to PREVIOUS_CHECKPOINT; a resume from it recomputes
    the generations in between to the same rows."""
    run_dir = Path(run_dir)
    damaged: list[str] = []
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        path = run_dir / name
        if not path.exists():
            continue
        try:
            state = restore(_npz_arrays(path))
        except _NPZ_ERRORS as err:
            damaged.append(f"{name} is damaged ({_why(err)})")
            continue
        if damaged:
            log.warning("%s: %s; resuming from %s (the generations since are computed again, "
                        "to the same results)", run_dir, damaged[0], name)
        return state
    if not damaged:
        return None
    raise RunDirError(run_dir, "no checkpoint to resume from: " + "; ".join(damaged),
                      f"restore {CHECKPOINT} from a copy, or delete {CHECKPOINT} and "
                      f"{PREVIOUS_CHECKPOINT} to compute the run again from its first "
                      "generation in this directory (to the same results)")


__all__ = ["ADDED_KEYS", "best_dir_at", "completed", "final_at", "has_checkpoint", "read_best",
           "read_best_body", "read_checkpoint", "read_config", "read_final", "read_final_history",
           "read_json", "read_provenance", "read_text", "read_yaml", "resolved_config",
           "run_config"]
