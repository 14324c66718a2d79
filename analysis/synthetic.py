"""Synthetic run directories with known answers (a test and benchmark helper, not analysis code).

`analysis/` reads only the run-directory contract (`docs/run-directory.md`), so it can be tested
without the evolution engine: these writers produce exactly the files a real run leaves behind
(`.hydra/config.yaml`, `provenance.json`, `generations.csv`, `variation.csv`, `final.json`), with
performance levels chosen by the caller so the statistics have a known answer.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

GENERATION_COLUMNS = (
    "generation",
    "steps",
    "fitness_best",
    "fitness_mean",
    "fitness_centroid",
    "post_eval",
    "best_post_eval",
    "wall_time",
    "steps_per_second",
)

#: Default final performance level per condition: co-evolving clearly above the other two.
DEFAULT_LEVELS: dict[str, float] = {"fixed": 1000.0, "coevolving": 1600.0, "pre_evolved": 1050.0}

#: The study's design (issue 16): the walker and HalfCheetah in all three conditions, the
#: 7-element chain co-evolving and pre-evolved only (the paper runs no fixed chains).
STUDY_DESIGN: dict[str, tuple[str, ...]] = {
    "walker": ("fixed", "coevolving", "pre_evolved"),
    "cheetah": ("fixed", "coevolving", "pre_evolved"),
    "chain7": ("coevolving", "pre_evolved"),
}
#: Body genes per robot (`coevolve.body`'s counts); any other robot (a plugin's) gets 12.
BODY_GENES = {"walker": 14, "cheetah": 34, "chain7": 32, "chain13": 62}


def _config(robot: str, condition: str, seed: int, budget_steps: int, extra: Mapping[str, Any]):
    cfg: dict[str, Any] = {
        "robot": {"name": robot, "n_body_genes": BODY_GENES.get(robot, 12)},
        "condition": {
            "name": condition,
            "evolve_body": condition == "coevolving",
            "pre_evolved_source": "multirun/x/best.npz" if condition == "pre_evolved" else None,
        },
        "seed": int(seed),
        "seeding": "independent",
        "budget": {"steps": int(budget_steps)},
        "es": {"sigma": 0.02, "lr": 0.01, "batch_size": 20, "weight_decay": {"kind": "l1"}},
        "post_eval": {"episodes": 3},
        "workers": 1,
    }
    for dotted, value in extra.items():
        node = cfg
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return cfg


def _csv(path: Path, header: Sequence[str], columns: Sequence[np.ndarray], fmts: Sequence[str]):
    """Write columns fast (np.savetxt is slow for the benchmark's 600k rows)."""
    row_fmt = ",".join(fmts)
    rows = (row_fmt % values for values in zip(*columns, strict=True))
    path.write_text(",".join(header) + "\n" + "".join(r + "\n" for r in rows))


def write_run(
    run_dir: str | Path,
    *,
    robot: str = "walker",
    condition: str = "coevolving",
    seed: int = 0,
    n_generations: int = 50,
    budget_steps: int = 1_000_000,
    level: float | None = None,
    spread: float = 100.0,
    noise: float = 50.0,
    status: str = "finished",
    fraction_done: float = 1.0,
    error: str | None = None,
    commit: str | None = "0123456789abcdef0123456789abcdef01234567",
    dirty: bool | None = False,
    write_final: bool | None = None,
    write_variation: bool = True,
    write_best: bool = False,
    variation_every: float | None = None,
    steps: Sequence[float] | None = None,
    post_eval: Sequence[float] | None = None,
    final_mean: float | None = None,
    config_extra: Mapping[str, Any] | None = None,
    rng: np.random.Generator | int | None = None,
) -> Path:
    """Write one synthetic run directory and return its path.

    The run's final level is ``level`` (default per condition) plus N(0, spread); `post_eval` rises
    towards it with per-generation noise, and `best_post_eval` is its running maximum, as in a real
    run. Steps grow by roughly ``budget_steps / n_generations`` per generation and the last one
    crosses the budget. ``fraction_done < 1`` writes only that share of generations (a run killed
    or still running). Pass ``steps`` and ``post_eval`` to write exact values instead.
    ``write_final`` defaults to ``status == "finished"``. ``write_best`` writes a `best.npz`
    whose body genes are small random ones of the robot's count (its post-evaluation is the
    run's last best), so the body figures (5, 7) have bodies to draw.
    """
    run_dir = Path(run_dir)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    level = DEFAULT_LEVELS.get(condition, 1000.0) if level is None else level
    if write_final is None:
        write_final = status == "finished"

    if steps is not None:
        steps_arr = np.asarray(steps, dtype=np.int64)
        n_generations = len(steps_arr)
    else:
        inc = rng.uniform(0.8, 1.2, size=n_generations)
        inc *= budget_steps * (1 + 0.5 / n_generations) / inc.sum()
        steps_arr = np.cumsum(np.maximum(inc, 1.0)).astype(np.int64)
    gen = np.arange(1, n_generations + 1)
    if post_eval is not None:
        pe = np.asarray(post_eval, dtype=float)
    else:
        target = level + rng.normal(0.0, spread)
        t = steps_arr / float(budget_steps)
        pe = target * (1 - np.exp(-4 * t)) + rng.normal(0.0, noise, size=n_generations)
    n_done = max(0, min(n_generations, int(np.ceil(fraction_done * n_generations))))
    steps_arr, gen, pe = steps_arr[:n_done], gen[:n_done], pe[:n_done]
    best = np.maximum.accumulate(pe) if n_done else pe

    (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    cfg = _config(robot, condition, seed, budget_steps, config_extra or {})
    (run_dir / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (run_dir / ".hydra" / "overrides.yaml").write_text(
        yaml.safe_dump([f"robot={robot}", f"condition={condition}", f"seed={seed}"])
    )

    fb = pe + np.abs(rng.normal(0.0, noise, size=n_done))
    wall = np.cumsum(rng.uniform(0.9, 1.1, size=n_done))
    sps = np.diff(np.concatenate([[0], steps_arr])) / np.diff(np.concatenate([[0.0], wall]))
    _csv(
        run_dir / "generations.csv",
        GENERATION_COLUMNS,
        [gen, steps_arr, fb, pe - noise, pe - noise / 2, pe, best, wall, sps],
        ["%d", "%d", "%.6f", "%.6f", "%.6f", "%.6f", "%.6f", "%.3f", "%.1f"],
    )

    if write_variation and n_done:
        every = variation_every or max(1.0, 2.5 * budget_steps / n_generations)
        crossed = np.flatnonzero(np.diff(np.floor(np.concatenate([[0], steps_arr]) / every)) > 0)
        vs = steps_arr[crossed]
        frac = vs / float(budget_steps)
        control = 0.01 + 0.05 * np.exp(-20 * frac) + np.abs(rng.normal(0, 0.002, size=len(vs)))
        if condition == "coevolving":
            body = 0.005 + 0.03 * np.exp(-20 * frac) + np.abs(rng.normal(0, 0.001, size=len(vs)))
        else:
            body = np.zeros(len(vs))
        _csv(
            run_dir / "variation.csv",
            ("steps", "control_variation", "body_variation"),
            [vs, control, body],
            ["%d", "%.6g", "%.6g"],
        )

    if write_final:
        mean = float(best[-1] - rng.uniform(0, noise)) if final_mean is None else final_mean
        returns = (mean + rng.normal(0, noise, size=10)).tolist()
        final = {"episodes": 10, "mean": mean, "std": float(np.std(returns)),
                 "returns": returns, "seeds": list(range(10))}
        (run_dir / "final.json").write_text(json.dumps(final))

    if write_best and n_done:
        from coevolve import rundir

        genes = rng.normal(0.0, 0.3, size=BODY_GENES.get(robot, 12))
        rundir.write_npz(run_dir / rundir.BEST, {
            "brain": np.zeros(4), "body_genes": genes, "norm_mean": np.zeros(2),
            "norm_std": np.ones(2), "generation": np.array(n_done),
            "post_eval": np.array(float(f"{best[-1]:.6f}")),  # as generations.csv holds it
        })

    if status == "failed" and error is None:
        error = "RuntimeError: synthetic failure"
    prov = {
        "status": status,
        "error": error if status == "failed" else None,
        "robot": robot,
        "condition": condition,
        "seed": int(seed),
        "budget_steps": int(budget_steps),
        "steps_done": int(steps_arr[-1]) if n_done else 0,
        "git": {"commit": commit, "dirty": dirty},
        "packages": {"python": "3.11.7", "numpy": np.__version__, "pybullet": "3.2.7"},
        "platform": "synthetic",
        "host": "synthetic",
        "command": ["python", "-m", "coevolve", f"robot={robot}", f"condition={condition}"],
        "started": "2026-01-01T00:00:00",
        "ended": "2026-01-01T01:00:00" if status in ("finished", "failed") else None,
        "config": cfg,  # the resolved config, as a run records it
    }
    (run_dir / "provenance.json").write_text(json.dumps(prov, indent=1))
    return run_dir


def write_sweep(
    root: str | Path,
    *,
    robots: Iterable[str] = ("walker", "cheetah"),
    conditions: Iterable[str] = ("fixed", "coevolving"),
    seeds: Iterable[int] = range(5),
    levels: Mapping[tuple[str, str], float] | Mapping[str, float] | None = None,
    seed: int = 0,
    **run_kwargs: Any,
) -> list[Path]:
    """Write a Hydra-like sweep ``<root>/<robot>/<condition>/seed_<n>`` and return the run dirs.

    ``levels`` maps a condition or a (robot, condition) pair to its mean final performance.
    Also writes the ``multirun.yaml`` Hydra puts at a sweep root (analysis must ignore it).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    (root / "multirun.yaml").write_text("hydra:\n  mode: MULTIRUN\n")
    levels = dict(levels or {})
    rng = np.random.default_rng(seed)
    paths = []
    for robot in robots:
        for condition in conditions:
            level = levels.get((robot, condition), levels.get(condition))  # type: ignore[call-overload]
            for s in seeds:
                paths.append(
                    write_run(
                        root / robot / condition / f"seed_{s}",
                        robot=robot, condition=condition, seed=s, level=level, rng=rng,
                        **run_kwargs,
                    )
                )
    return paths


def write_study(
    root: str | Path,
    design: Mapping[str, Iterable[str]] = STUDY_DESIGN,
    *,
    seeds: Iterable[int] | Mapping[str, Iterable[int]] = range(5),
    levels: Mapping[tuple[str, str], float] | Mapping[str, float] | None = None,
    seed: int = 0,
    **run_kwargs: Any,
) -> list[Path]:
    """Write a study of several robots, each with its own conditions: ``design`` maps a robot
    to the conditions it was run in (a robot or condition not in it is absent, as in a real
    study; any name works, e.g. a plugin's robot). ``seeds`` may map a robot to its own seeds.
    Returns the run dirs."""
    paths = []
    for i, (robot, conditions) in enumerate(design.items()):
        robot_seeds = seeds.get(robot, range(5)) if isinstance(seeds, Mapping) else seeds
        paths += write_sweep(root, robots=[robot], conditions=list(conditions),
                             seeds=list(robot_seeds), levels=levels, seed=seed + i,
                             **run_kwargs)
    return paths
