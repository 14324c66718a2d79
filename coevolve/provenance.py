"""Provenance: what produced a run (code version, packages, machine, command, config), and a
review command over run or sweep directories.

    python -m coevolve.provenance <run dir or sweep dir> [...]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import functools
import importlib.metadata
import json
import os
import platform
import re
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

from coevolve import rundir
from coevolve.config import NON_RESULT_KEYS

PACKAGES = ("numpy", "pybullet", "threadpoolctl", "hydra-core", "omegaconf", "scipy", "pandas",
            "seaborn", "matplotlib", "coevolve")


def now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


# what a run computes with, of the checkout coevolve is imported from: a run directory committed
# beside the code (results/, as this project keeps its study) is data, so its changes while a
# study runs leave the tree clean; so do docs, tests and the analysis
CODE_PATHS = ("coevolve", "hydra_plugins", "pyproject.toml", "setup.py")


@functools.cache  # asked at every start and resume, and by the tracker: once a process
def git_state(root: Path | None = None) -> dict[str, Any]:
    """The commit of the checkout coevolve is imported from (or `root`), and whether its code
    (`CODE_PATHS`, tracked files) differs from that commit; None outside git."""
    root = root or Path(__file__).resolve().parent.parent

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                                 timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = (git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS)
              if commit else None)
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def packages() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


# set by a sweep for its jobs: the command the user typed, as JSON
SWEEP_ARGV = "COEVOLVE_SWEEP_ARGV"


def command() -> list[str]:
    """The command the user typed: for a sweep's job, the sweep's (a launcher's worker process,
    joblib's loky or submitit's, has an argv of its own), else this process's."""
    sweep = os.environ.get(SWEEP_ARGV)
    if sweep:
        with contextlib.suppress(ValueError):
            return [str(a) for a in json.loads(sweep)]
    return list(getattr(sys, "orig_argv", [sys.executable, *sys.argv]))


def cpu_model() -> str:
    """The CPU's model name (results do not depend on it, by design: the record lets anyone
    check that claim)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    return {"platform": platform.platform(), "host": socket.gethostname(), "cpu": cpu_model(),
            "command": command()}


def _path_order(path: Path) -> list[tuple[int, int | str]]:
    """Numbers in a path compared as numbers, so seed_2 comes before seed_10."""
    return [(0, int(t)) if t.isdigit() else (1, t) for t in re.split(r"(\d+)", str(path)) if t]


def find_runs(paths: rundir.Dirs) -> list[Path]:
    """Every run directory under `paths` (a directory or several), resolved, in path order
    with seeds (and any other numbers) in numeric order."""
    return sorted({p.resolve() for p in rundir.find_runs(paths)}, key=_path_order)


def review(paths: rundir.Dirs) -> tuple[list[dict[str, Any]], dict[str, list[Any]], list[str]]:
    """(one row per run, config keys that differ between runs -> values, warnings). On each
    run's summary, the review's own rule: a run resumed under other code counts every code
    version it computed under."""
    rows, configs, warnings = [], [], []
    computed_under: list[str | None] = []  # every run's commits, each once per run
    for run_dir in find_runs(paths):
        run = rundir.run_summary(run_dir)
        computed_under += run.commits
        warnings += run.problems
        warnings += [f"{run_dir}: {d} (which is it?)" for d in run.disagreements]
        status = run.recorded or "unknown"
        if status == rundir.FINISHED and run.state != rundir.FINISHED:
            status = "finished?"  # said finished but its final re-test is missing
        last, prov = run.last, run.provenance
        rows.append({
            "run": str(run_dir), "robot": run.robot, "condition": run.condition,
            "seed": run.seed, "status": status,
            "steps": run.steps_done or 0,
            "budget": run.budget,
            "best_post_eval": float(last["best_post_eval"]) if "best_post_eval" in last else None,
            "commit": (run.commit or "")[:10] or None,
            "dirty": any(g.get("dirty") for g in run.starts) or run.dirty,
            "commits": [(c or "")[:10] or "None" for c in run.commits],
            "error": prov.get("error"), "stopped": run.stopped,
        })
        configs.append(run.flat_config)
    differing = rundir.differing_keys(configs)
    mixed = rundir.versions_warning(computed_under)
    if mixed:
        warnings.append(mixed)
    for r in rows:
        if len(r["commits"]) > 1:
            warnings.append(f"{r['run']} was resumed under other code: "
                            + " -> ".join(r["commits"]))
    dirty = [r["run"] for r in rows if r["dirty"]]
    if dirty:
        warnings.append(f"{len(dirty)} run(s) ran from a dirty work tree (uncommitted changes)")
    return rows, differing, warnings


def split_differing(rows: list[dict[str, Any]], differing: dict[str, list[Any]],
                    ) -> tuple[dict[str, list[Any]], dict[str, list[Any]], list[str]]:
    """(keys that vary among runs of one robot and condition: a real difference of experiment;
    keys that vary so too but cannot change a result, `NON_RESULT_KEYS`: how a run ran, such as
    evaluation.workers or world.loop, not what it computed; the keys that just follow robot,
    condition, seed)."""
    groups: dict[tuple[Any, Any], list[int]] = {}
    for i, r in enumerate(rows):
        groups.setdefault((r["robot"], r["condition"]), []).append(i)
    within, harmless, between = {}, {}, []
    for key, values in differing.items():
        varies = key not in ("seed", "condition.source") and any(
            len({rundir.config_value(values[i]) for i in idx}) > 1 for idx in groups.values())
        if not varies:
            between.append(key)
        elif key.startswith(NON_RESULT_KEYS):
            harmless[key] = values
        else:
            within[key] = values
    return within, harmless, between


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coevolve.provenance",
                                     description="Review the provenance of runs and sweeps.")
    parser.add_argument("paths", nargs="+", type=Path, help="run or sweep directories")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.paths if not p.exists()]
    if missing:
        print(f"no such directory: {', '.join(missing)}", file=sys.stderr)
        return 2
    rows, differing, warnings = review(args.paths)
    if args.json:
        print(json.dumps({"runs": rows, "differing": differing, "warnings": warnings}, indent=2))
        return 0
    if not rows:
        print(f"no runs found (no {rundir.PROVENANCE} or {rundir.GENERATIONS} under the given "
              "directories)")
        return 1
    cols = ("robot", "condition", "seed", "status", "steps", "best_post_eval", "commit", "dirty")
    table = [[("" if r[c] is None else f"{r[c]:.2f}" if isinstance(r[c], float) else str(r[c]))
              for c in cols] for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in table)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)))
    for t in table:
        print("  ".join(v.ljust(w) for v, w in zip(t, widths, strict=True)))
    for r in rows:
        if r["error"]:
            print(f"failed: {r['run']}: {r['error']}")
    within, harmless, between = split_differing(rows, differing)
    for title, keys in (("config keys that differ between runs of one robot and condition", within),
                        ("config keys that differ too, but cannot change a result (how a run "
                         "ran, not what it computed)", harmless)):
        if keys:
            print(f"\n{title}:")
            for k, values in keys.items():
                print(f"  {k}: {', '.join(sorted({json.dumps(v) for v in values}))}")
    if between:
        print("\nconfig keys that differ with the robot, condition or seed: "
              + ", ".join(between))
    if len(rows) > 1 and not within:
        print("\nno other config key that can change a result differs between the runs")
    for w in warnings:
        print(f"warning: {w}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
