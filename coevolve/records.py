"""The run directory's records (docs/run-directory.md): CSVs flushed row by row, atomic JSON/NPZ.

This is the only writer of the files that `analysis/` reads.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from coevolve.body import make_body
from coevolve.evolution.engine import Individual
from coevolve.files import atomic_write, write_json, write_npz

GENERATION_COLUMNS = (
    "generation", "steps", "fitness_best", "fitness_mean", "fitness_centroid", "post_eval",
    "best_post_eval", "post_eval_source", "episodes", "episode_steps_mean", "weight_size",
    "body_gene_abs_mean", "wall_time", "steps_per_second",
)
WALL_CLOCK_COLUMNS = ("wall_time", "steps_per_second")
FINAL, FINAL_HISTORY = "final.json", "final_history.json"
VARIATION_COLUMNS = ("steps", "control_variation", "body_variation",
                     "control_variation_centroid", "body_variation_centroid")


def _cell(v: object) -> str:
    return repr(float(v)) if isinstance(v, float | np.floating) else str(v)


class _Table:
    """An append-only CSV whose rows are flushed as they come."""

    def __init__(self, path: Path, columns: tuple[str, ...]) -> None:
        self.path, self.columns = path, columns

    def keep(self, keep_row) -> None:
        """Drop the rows a resumed run will write again (and any half-written last line)."""
        if not self.path.exists():
            atomic_write(self.path, ",".join(self.columns) + "\n")
            return
        lines = self.path.read_text().split("\n")
        header, rows = lines[0], [line for line in lines[1:] if line]
        if lines[-1] != "":  # a last line without newline was cut mid-write
            rows = rows[:-1]
        names = header.split(",")
        kept = [r for r in rows if len(r.split(",")) == len(names)
                and keep_row(dict(zip(names, r.split(","), strict=True)))]
        atomic_write(self.path, "\n".join([header, *kept]) + "\n")

    def append(self, row: dict[str, object]) -> None:
        with open(self.path, "a") as f:
            f.write(",".join(_cell(row[c]) for c in self.columns) + "\n")
            f.flush()


class RunRecorder:
    """Writes generations.csv, variation.csv, best.npz, best_body.json and final.json."""

    def __init__(self, run_dir: Path, robot: str, squash: str,
                 body_options: dict[str, float] | None = None) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.body = make_body(robot, squash, **(body_options or {}))
        self.generations = _Table(self.dir / "generations.csv", GENERATION_COLUMNS)
        self.variations = _Table(self.dir / "variation.csv", VARIATION_COLUMNS)

    def resume(self, generations: int, steps: int) -> None:
        self.generations.keep(lambda r: int(r["generation"]) <= generations)
        self.variations.keep(lambda r: int(r["steps"]) <= steps)

    def generation(self, row: dict[str, object]) -> None:
        self.generations.append(row)

    def variation(self, row: dict[str, object]) -> None:
        self.variations.append(row)

    def best(self, individual: Individual) -> None:
        write_npz(self.dir / "best.npz", individual.arrays())
        write_json(self.dir / "best_body.json", {
            "robot": self.body.robot, "squash": self.body.squash,
            "generation": individual.generation, "post_eval": individual.post_eval,
            "genes": individual.body.tolist(),
            "physical": self.body.physical(individual.body),
        })

    def final(self, result: dict[str, object]) -> None:
        write_json(self.dir / FINAL, result)

    @staticmethod
    def supersede_final_in(run_dir: Path) -> None:
        """Before a finished run is extended: its final.json joins final_history.json (the
        re-tests at earlier budgets, oldest first), and the run has no final until its new end.
        Safe to repeat after a kill: a final already in the history is not added twice."""
        path, history_path = Path(run_dir) / FINAL, Path(run_dir) / FINAL_HISTORY
        if not path.exists():
            return
        final = json.loads(path.read_text())
        history = json.loads(history_path.read_text()) if history_path.exists() else []
        if final not in history:
            write_json(history_path, [*history, final])
        path.unlink()
