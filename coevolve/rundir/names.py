"""The run directory's names: its files, the columns of its tables, the layout of a sweep, and
the two errors every reader and writer of it raises."""

from __future__ import annotations

import re
from pathlib import Path

# ------------------------------------------------------------------------------------ files
HYDRA_DIR = ".hydra"
CONFIG = f"{HYDRA_DIR}/config.yaml"
HYDRA_RECORD = f"{HYDRA_DIR}/hydra.yaml"
OVERRIDES = f"{HYDRA_DIR}/overrides.yaml"
PROVENANCE = "provenance.json"
GENERATIONS = "generations.csv"
VARIATION = "variation.csv"
BEST = "best.npz"
BEST_BODY = "best_body.json"
FINAL = "final.json"
FINAL_HISTORY = "final_history.json"
MILESTONES = "milestones"  # milestones/<budget>/: the best individual of each budget extended past
CHECKPOINT = "checkpoint.npz"
PREVIOUS_CHECKPOINT = "checkpoint.previous.npz"  # the fallback if CHECKPOINT is damaged
LOG = "coevolve.log"
LOCK = ".lock"
TRACKING = "mlflow.json"  # with logger=mlflow: the MLflow run this run continues
JOBS = ".jobs"  # in a sweep directory: .jobs/<command>/<job number>.json, per sweep command
SWEEP_RECORD = "multirun.yaml"  # in a sweep directory: Hydra's record of the latest command
DEFAULT_SUBDIR = "${robot.name}/${condition.name}/seed_${seed}"

# ---------------------------------------------------------------------------------- columns
GENERATION_COLUMNS = (
    "generation", "steps", "fitness_best", "fitness_mean", "fitness_centroid", "post_eval",
    "best_post_eval", "post_eval_source", "episodes", "episode_steps_mean", "weight_size",
    "body_gene_abs_mean", "wall_time", "steps_per_second",
)
WALL_CLOCK_COLUMNS = ("wall_time", "steps_per_second")
VARIATION_COLUMNS = ("steps", "control_variation", "body_variation",
                     "control_variation_centroid", "body_variation_centroid")
TEXT_COLUMNS = ("post_eval_source",)  # every other known column holds finite numbers
BEST_KEYS = ("brain", "body_genes", "norm_mean", "norm_std", "generation", "post_eval")

# provenance.json's status: interrupted is a stop signal's end (its last entry of
# `interruptions` says which and where), which the same command continues
RUN_STATES = ("running", "finished", "failed", "interrupted")

FRESH_START = ("move the directory away (or choose another: hydra.run.dir=... or "
               "hydra.sweep.dir=...) to compute the run afresh")


# ----------------------------------------------------------------------------------- layout
def milestone_dir(run_dir: Path, budget: float) -> Path:
    """Where a run extended past `budget` keeps that budget's best.npz and best_body.json."""
    return Path(run_dir) / MILESTONES / str(int(budget))


SEED_DIR = re.compile(r"seed[_=-]?(\d+)")


def seed_from_path(path: Path) -> int | None:
    """The seed a run directory's name says (`seed_3`), if it says one."""
    m = SEED_DIR.fullmatch(Path(path).name)
    return int(m.group(1)) if m else None


# ----------------------------------------------------------------------------------- errors
class RunDirError(ValueError):
    """A run-directory file that breaks the contract. One line: file, problem, way out."""

    def __init__(self, path: Path | str, problem: str, way_out: str | None = None) -> None:
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}" + (f"; {way_out}" if way_out else ""))


class WriteError(OSError):
    """A run-directory file that could not be written (disk full, read-only, immutable)."""

    def __init__(self, path: Path, err: OSError) -> None:
        super().__init__(err.errno, f"could not write {path}: {err.strerror or err}")
        self.path = path

    def __str__(self) -> str:  # without OSError's "[Errno 28]" prefix
        return str(self.strerror)


__all__ = ["BEST", "BEST_BODY", "BEST_KEYS", "CHECKPOINT", "CONFIG", "DEFAULT_SUBDIR", "FINAL",
           "FINAL_HISTORY", "FRESH_START", "GENERATIONS", "GENERATION_COLUMNS", "HYDRA_DIR",
           "HYDRA_RECORD", "JOBS", "LOCK", "LOG", "MILESTONES", "OVERRIDES", "PREVIOUS_CHECKPOINT",
           "PROVENANCE", "RUN_STATES", "SEED_DIR", "SWEEP_RECORD", "TEXT_COLUMNS", "TRACKING",
           "VARIATION", "VARIATION_COLUMNS", "WALL_CLOCK_COLUMNS", "RunDirError", "WriteError",
           "milestone_dir", "seed_from_path"]
