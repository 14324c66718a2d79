"""What a run reports, written into its run directory (the engine's `Recorder`): generations.csv
and variation.csv row by row, best.npz with best_body.json, final.json.

File names, formats and writers are coevolve.rundir's; this adapts the engine's reports to them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coevolve import rundir
from coevolve.evolution.engine import Individual
from coevolve.robots import make_body
from coevolve.rundir import (  # noqa: F401 - the contract's columns, as the tests import them
    FINAL,
    FINAL_HISTORY,
    GENERATION_COLUMNS,
    VARIATION_COLUMNS,
    WALL_CLOCK_COLUMNS,
)


def _cell(v: object) -> str:
    return repr(float(v)) if isinstance(v, float | np.floating) else str(v)


class RunRecorder:
    """Writes generations.csv, variation.csv, best.npz, best_body.json and final.json."""

    def __init__(self, run_dir: Path, robot: str, squash: str,
                 body_options: dict[str, float] | None = None) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.body = make_body(robot, squash, **(body_options or {}))

    def resume(self, generations: int, steps: int) -> None:
        """Keep the rows up to the checkpoint (all of them must be there); drop the rest."""
        rundir.keep_rows(self.dir / rundir.GENERATIONS, GENERATION_COLUMNS,
                         lambda r: r["generation"] <= generations, needed=generations)
        rundir.keep_rows(self.dir / rundir.VARIATION, VARIATION_COLUMNS,
                         lambda r: r["steps"] <= steps)

    def _append(self, name: str, columns: tuple[str, ...], row: dict[str, object]) -> None:
        rundir.append_row(self.dir / name, ",".join(_cell(row[c]) for c in columns))

    def generation(self, row: dict[str, object]) -> None:
        self._append(rundir.GENERATIONS, GENERATION_COLUMNS, row)

    def variation(self, row: dict[str, object]) -> None:
        self._append(rundir.VARIATION, VARIATION_COLUMNS, row)

    def best(self, individual: Individual) -> None:
        rundir.write_npz(self.dir / rundir.BEST, individual.arrays())
        rundir.write_json(self.dir / rundir.BEST_BODY, {
            "robot": self.body.robot, "squash": self.body.squash,
            "generation": individual.generation, "post_eval": individual.post_eval,
            "genes": individual.body.tolist(),
            "physical": self.body.physical(individual.body),
        })

    def final(self, result: dict[str, object]) -> None:
        rundir.write_json(self.dir / FINAL, result)

    @staticmethod
    def supersede_final_in(run_dir: Path) -> None:
        """Before a finished run is extended: its final.json joins final_history.json (the
        re-tests at earlier budgets, oldest first), its best individual is kept under
        milestones/<budget>/, and the run has no final until its new end. Safe to repeat after
        a kill: a final already in the history is not added twice."""
        path = Path(run_dir) / FINAL
        final = rundir.read_final(run_dir)
        if final is None:
            return
        if "budget_steps" in final:
            rundir.keep_milestone_best(run_dir, final["budget_steps"])
        history = rundir.read_final_history(run_dir)
        if final not in history:
            rundir.write_json(Path(run_dir) / FINAL_HISTORY, [*history, final])
        path.unlink()

    @staticmethod
    def reinstate_final_in(run_dir: Path, budget: int, steps: int) -> dict[str, object] | None:
        """A run back at a budget it had finished, with no generation since (an extension
        stopped before its first new generation, then the earlier command again): that
        budget's re-test returns from final_history.json to final.json, and the run is as it
        was before the extension began. None when the history has no re-test of this budget
        ending at `steps`."""
        history = rundir.read_final_history(run_dir)
        at = [i for i, f in enumerate(history)
              if f.get("budget_steps") == budget and f.get("steps") == steps]
        if not at:
            return None
        final = history.pop(at[-1])
        rundir.write_json(Path(run_dir) / FINAL, final)
        if history:
            rundir.write_json(Path(run_dir) / FINAL_HISTORY, history)
        else:
            (Path(run_dir) / FINAL_HISTORY).unlink()
        return final
