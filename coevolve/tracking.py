"""Experiment tracking (`logger=mlflow`): each run also logged to MLflow as it goes.

The run directory stays the record; the tracker is a view of it for a lab's MLflow. A run is one
MLflow run: the resolved config as parameters (every key, dotted), one metric batch per generation
at step = environment steps (`best_post_eval`, `post_eval`, `fitness_mean`, `steps_per_second`,
... every number of its `generations.csv` row), the variation records, the final re-test
(`final_mean`, `final_std`), and `best_body.json`, `final.json` and a picture of the best body as
artifacts. The MLflow run's id is kept in the run directory (`mlflow.json`), so a resumed or
extended run continues the same MLflow run; rows it logged before are not logged again, and rows
that a kill kept from reaching MLflow are sent on resume, so its history is the run's CSVs.

With `logger=none` (the default) `tracked` hands the run its recorder unchanged and mlflow is
never imported: tracking costs nothing. With MLflow, metrics are queued (MLflow's asynchronous
logging) and flushed when the run ends, so a generation does not wait on the store. A tracker
that fails (a server down, a full disk) logs one warning and stops tracking; the run goes on.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import json
import logging
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from coevolve import provenance, rundir
from coevolve.evolution.engine import Individual, Recorder

log = logging.getLogger("coevolve")
TRACKING_FILE = rundir.TRACKING  # in the run directory: which MLflow run it is
HISTORY_METRIC = "generation"  # logged with every generation: its history says what was sent
VARIATION_KEYS = ("control_variation", "body_variation")
PENDING = 100  # queued batches waited for at once (long done by then, in a real run)


def tracked(cfg: dict[str, Any], run_dir: Path,
            recorder: Recorder) -> contextlib.AbstractContextManager[Recorder]:
    """The recorder the run reports to: `recorder` itself, or it wrapped by a tracker as the
    config's `logger` says. As a context manager: the tracked run ends with the run (finished,
    or failed / killed with the exception that ended it)."""
    name = (cfg.get("logger") or {}).get("name", "none")
    if name == "none":
        return contextlib.nullcontext(recorder)
    if name == "mlflow":
        return MlflowRecorder(recorder, cfg, Path(run_dir))
    raise ValueError(f"logger.name={name!r}: allowed none, mlflow")


def flat_params(cfg: dict[str, Any]) -> dict[str, str]:
    """The resolved config as MLflow parameters: dotted keys, values as text."""
    return rundir.flatten(cfg, leaf=_param)


def _param(value: Any) -> str:
    return json.dumps(value) if isinstance(value, list) else str(value)


def _rows(table) -> list[dict[str, Any]]:
    """The rows of a run's table as read by the run-directory owner (none when absent)."""
    return [] if table is None else table.to_dict("records")


def _numbers(row: dict[str, Any]) -> dict[str, float]:
    out = {}
    for key, value in row.items():
        try:
            out[key] = float(value)
        except (TypeError, ValueError):  # post_eval_source: a word, not a metric
            continue
    return out


@contextlib.contextmanager
def _store_lock(uri: str) -> Iterator[None]:
    """For a SQLite store, one process at a time may open it: MLflow creates its tables on
    first use, and parallel jobs creating them at once fail (the other stores need nothing)."""
    prefix = "sqlite:///"  # then the file: relative, or absolute with one more slash
    path = uri[len(prefix):].split("?")[0] if uri.startswith(prefix) else ""
    if not path or path == ":memory:":
        yield
        return
    db = Path(path)
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".lock"), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class MlflowRecorder:
    """A `Recorder` that writes the run directory through `inner` and logs to MLflow."""

    def __init__(self, inner: Recorder, cfg: dict[str, Any], run_dir: Path) -> None:
        self.inner, self.cfg, self.dir = inner, cfg, run_dir
        self.client: Any = None
        self.run_id: str | None = None
        self.logged_to = -1  # the last step (env steps) whose generation MLflow has
        self.varied_to = -1  # ... and whose variation record
        self.best_individual: Individual | None = None
        self.pending: list[Any] = []  # queued metric batches (MLflow's RunOperations)

    # ------------------------------------------------------------------ the MLflow run
    def __enter__(self) -> MlflowRecorder:
        self._safely("start", self._start)
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None,
                 tb: object) -> None:
        status = ("FINISHED" if kind is None else
                  "FAILED" if issubclass(kind, Exception) else "KILLED")
        self._safely("end", lambda: self._end(status))

    def _start(self) -> None:
        import mlflow
        from mlflow import MlflowClient

        logger = self.cfg["logger"]
        uri = logger.get("tracking_uri") or mlflow.get_tracking_uri()
        with _store_lock(uri):
            self.client = MlflowClient(uri)
            self.client.search_experiments(max_results=1)  # creates a new store's tables
        previous = self._previous(uri)
        if previous is not None:
            self.run_id = previous
            self.client.update_run(previous, status="RUNNING")
            self._note_changed_params()
            log.info("mlflow: continuing run %s in %s", previous, uri)
        else:
            experiment = self._experiment(logger["experiment"])
            r, c = self.cfg["robot"]["name"], self.cfg["condition"]["name"]
            run = self.client.create_run(
                experiment, run_name=f"{r}/{c}/seed_{self.cfg['seed']}",
                tags={"coevolve.run_dir": str(self.dir.resolve()),
                      "mlflow.source.git.commit": provenance.git_state().get("commit") or "",
                      "coevolve.host": provenance.machine()["host"]})
            self.run_id = run.info.run_id
            rundir.write_json(self.dir / TRACKING_FILE, {
                "tracking_uri": uri, "run_id": self.run_id, "experiment_id": experiment})
            params = flat_params(self.cfg)
            items = sorted(params.items())
            for i in range(0, len(items), 100):  # MLflow takes 100 parameters a call
                self.client.log_batch(self.run_id, params=[
                    mlflow.entities.Param(k, v) for k, v in items[i:i + 100]])
            log.info("mlflow: run %s in %s, experiment %r", self.run_id, uri,
                     logger["experiment"])

    def _previous(self, uri: str) -> str | None:
        """The MLflow run this directory's earlier attempts logged to, if it is in this store."""
        saved = rundir.read_json(self.dir / TRACKING_FILE)
        if not isinstance(saved, dict):
            return None
        if saved.get("tracking_uri") != uri:
            log.info("mlflow: this run was tracked in %s; now %s: a new MLflow run there",
                     saved.get("tracking_uri"), uri)
            return None
        try:
            run = self.client.get_run(saved["run_id"])
        except Exception:  # deleted from the store, or never reached it
            log.info("mlflow: run %s is not in %s any more: a new one", saved["run_id"], uri)
            return None
        return None if run.info.lifecycle_stage == "deleted" else saved["run_id"]

    def _experiment(self, name: str) -> str:
        found = self.client.get_experiment_by_name(name)
        if found is not None:
            return found.experiment_id
        try:
            return self.client.create_experiment(name)
        except Exception:  # another job of the sweep created it first
            return self.client.get_experiment_by_name(name).experiment_id

    def _note_changed_params(self) -> None:
        """A resumed run's config may differ in keys that compute nothing (workers, a larger
        budget): MLflow parameters cannot change, so the new values become `now/<key>` tags."""
        logged = self.client.get_run(self.run_id).data.params
        for key, value in flat_params(self.cfg).items():
            if key not in logged:
                self.client.log_param(self.run_id, key, value)
            elif logged[key] != value:
                self.client.set_tag(self.run_id, f"now/{key}", value)

    def _end(self, status: str) -> None:
        if self.run_id is None:
            return
        self._flush()
        self.client.set_terminated(self.run_id, status)

    def _flush(self) -> None:
        """Wait for the queued metric batches (this client's: MLflow's global flush would open
        its default store too)."""
        for operation in self.pending:
            operation.wait()
        self.pending.clear()

    def _safely(self, what: str, fn: Callable[[], None]) -> None:
        """Run a tracker call; on failure say so once and stop tracking, never the run."""
        if self.client is None and what != "start":
            return
        try:
            fn()
        except Exception as err:
            log.warning("mlflow: %s failed (%s: %s); this run goes on without tracking (its "
                        "run directory has everything)", what, type(err).__name__, err)
            self.client = None

    def _metrics(self, values: dict[str, float], step: int) -> None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        self.pending.append(self.client.log_batch(
            self.run_id, metrics=[Metric(k, v, now, step) for k, v in values.items()],
            synchronous=False))
        if len(self.pending) >= PENDING:
            self._flush()

    # --------------------------------------------------------------------- the Recorder
    def resume(self, generations: int, steps: int) -> None:
        self.inner.resume(generations, steps)
        self._safely("catching up", self._catch_up)

    def _catch_up(self) -> None:
        """Send the kept rows MLflow has not got (a kill may have cut its queue short)."""
        history = self.client.get_metric_history(self.run_id, HISTORY_METRIC)
        self.logged_to = max((m.step for m in history), default=-1)
        varied = self.client.get_metric_history(self.run_id, VARIATION_KEYS[0])
        self.varied_to = max((m.step for m in varied), default=-1)
        for row in _rows(rundir.read_generations(self.dir)):
            self._generation(_numbers(row))
        for row in _rows(rundir.read_variation(self.dir)):
            self._variation(_numbers(row))

    def generation(self, row: dict[str, float | int | str]) -> None:
        self.inner.generation(row)
        self._safely("logging a generation", functools.partial(self._generation,
                                                                _numbers(row)))

    def _generation(self, values: dict[str, float]) -> None:
        step = int(values.pop("steps"))
        if step > self.logged_to:
            self._metrics(values, step)
            self.logged_to = step

    def variation(self, row: dict[str, float | int]) -> None:
        self.inner.variation(row)
        self._safely("logging a variation record", functools.partial(self._variation,
                                                                      _numbers(row)))

    def _variation(self, values: dict[str, float]) -> None:
        step = int(values.pop("steps"))
        if step > self.varied_to:
            self._metrics(values, step)
            self.varied_to = step

    def best(self, individual: Individual) -> None:
        self.inner.best(individual)
        self.best_individual = individual

    def final(self, result: dict[str, object]) -> None:
        self.inner.final(result)
        self._safely("logging the final re-test", functools.partial(self._final, result))

    def _final(self, result: dict[str, Any]) -> None:
        self._metrics({"final_mean": float(result["mean"]), "final_std": float(result["std"])},
                      int(result["steps"]))
        for name in ("best_body.json", "final.json"):
            if (self.dir / name).exists():
                self.client.log_artifact(self.run_id, str(self.dir / name))
        body = getattr(self.inner, "body", None)  # the run's Body (a RunRecorder has it)
        if self.best_individual is not None and body is not None:
            from coevolve import render

            with tempfile.TemporaryDirectory() as tmp:
                image = render.render_bodies([(body, self.best_individual.body)])[0]
                picture = render.save_png(image, Path(tmp) / "best_body.png")
                self.client.log_artifact(self.run_id, str(picture))


__all__ = ["TRACKING_FILE", "MlflowRecorder", "flat_params", "tracked"]
