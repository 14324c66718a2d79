"""Experiment tracking (coevolve.tracking) against the real MLflow: a smoke sweep logged, then
found again through MLflow's Python API with its parameters and metric history; a killed run
resumed into the same MLflow run; results unchanged by tracking; nothing imported when off.

One SQLite store for the module (MLflow creates its tables once), one experiment per test.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import (
    PYTHON,
    ROOT,
    SMALL,
    assert_same_results,
    cli_env,
    column,
    compose,
    generations,
    kill_group,
    load_json,
    output,
    read_table,
    run_cli,
    run_inprocess,
    start_cli,
    wait_for_rows,
    without_wall_clock,
)

from coevolve import config, runner, tracking

mlflow = pytest.importorskip("mlflow", reason="the tracking tests need mlflow: pip install -e "
                             "'.[dev]' (or '.[mlflow]')")
RUN = ["robot=walker", "budget.steps=3000", "run.variation_every=500", *SMALL]


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> str:
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


def _client(uri: str):
    return mlflow.MlflowClient(uri)


def _runs(uri: str, experiment: str) -> list:
    found = _client(uri).get_experiment_by_name(experiment)
    assert found is not None, f"no experiment {experiment!r} in {uri}"
    return _client(uri).search_runs([found.experiment_id])


def _history(uri: str, run_id: str, key: str) -> list[tuple[int, float]]:
    return sorted((m.step, m.value) for m in _client(uri).get_metric_history(run_id, key))


def _as_logged(run_dir: Path, key: str) -> list[tuple[int, float]]:
    """generations.csv's column as MLflow should have it: (steps, value) per generation."""
    rows = generations(run_dir)
    return list(zip(column(rows, "steps", int), column(rows, key), strict=True))


# ------------------------------------------------------------------------------ off: no cost
def test_logger_none_hands_the_run_its_own_recorder():
    recorder = object()
    with tracking.tracked({"logger": {"name": "none"}}, Path("."), recorder) as got:
        assert got is recorder
    with tracking.tracked({}, Path("."), recorder) as got:  # a config from before `logger`
        assert got is recorder


def test_a_run_without_tracking_never_imports_mlflow(tmp_path):
    script = ("import sys; from helpers import run_inprocess, SMALL; "
              f"run_inprocess({str(tmp_path / 'run')!r}, ['budget.steps=600', *SMALL]); "
              "assert 'mlflow' not in sys.modules, 'mlflow imported with logger=none'")
    done = subprocess.run([PYTHON, "-c", script], cwd=ROOT / "tests", env=cli_env(),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


# --------------------------------------------------------------------------------- config
def test_logger_is_a_typed_group_off_by_default():
    assert config.plain(config.typed(compose([])))["logger"] == {
        "name": "none", "tracking_uri": None, "experiment": "coevolve-smoke"}
    cfg = config.plain(config.typed(compose(["logger=mlflow", "budget=paper",
                                             "logger.tracking_uri=http://tracker:5000"])))
    assert cfg["logger"] == {"name": "mlflow", "tracking_uri": "http://tracker:5000",
                             "experiment": "coevolve-paper"}
    with pytest.raises(Exception, match="wandb"):
        config.typed(compose(["logger.name=wandb"]))
    with pytest.raises(Exception, match="logger/neptune"):
        compose(["logger=neptune"])


def test_logger_keys_never_make_a_run_another_experiment():
    base = config.plain(config.typed(compose([])))
    tracked = config.plain(config.typed(compose(["logger=mlflow", "logger.experiment=x"])))
    assert runner._differences(base, tracked) == []
    before_logger = {k: v for k, v in base.items() if k != "logger"}  # runs made before it
    assert runner._differences(before_logger, tracked) == []
    assert runner._differences(base, {**base, "seed": 1}) == ["seed: 0 -> 1"]


def test_logger_mlflow_without_the_package_is_refused_naming_the_fix(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "mlflow" else real(name, *a))
    with pytest.raises(config.ConfigError, match=r"pip install -e '\.\[mlflow\]'"):
        config.validate(config.typed(compose(["logger=mlflow"])))


def test_flat_params_are_every_key_dotted():
    params = tracking.flat_params({"robot": {"name": "walker", "motor_coefs": [1.0, 2.0]},
                                   "seed": 3, "condition": {"source": None}})
    assert params == {"robot.name": "walker", "robot.motor_coefs": "[1.0, 2.0]", "seed": "3",
                      "condition.source": "None"}


def test_a_sqlite_store_is_opened_under_a_lock_beside_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with tracking._store_lock("sqlite:///stores/relative.db"):
        assert (tmp_path / "stores" / "relative.db.lock").exists()
    with tracking._store_lock(f"sqlite:///{tmp_path}/absolute.db"):
        assert (tmp_path / "absolute.db.lock").exists()
    with tracking._store_lock("http://127.0.0.1:5000"):  # a server: nothing to lock here
        pass
    assert sorted(p.name for p in tmp_path.rglob("*.lock")) == ["absolute.db.lock",
                                                                "relative.db.lock"]


# ----------------------------------------------------------------------------- the round trip
@pytest.mark.slow
def test_a_smoke_sweep_is_found_again_through_mlflow(store, tmp_path):
    sweep = tmp_path / "sweep"
    done = subprocess.run(
        [PYTHON, "-m", "coevolve", "-m", "hydra/launcher=local", "condition=fixed,coevolving",
         "seed=0", *RUN, "evaluation.workers=1", "logger=mlflow",
         f"logger.tracking_uri={store}", "logger.experiment=round-trip",
         f"hydra.sweep.dir={sweep}"],
        cwd=tmp_path, env=cli_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, output(done)[-3000:]
    runs = {r.data.params["condition.name"]: r for r in _runs(store, "round-trip")}
    assert sorted(runs) == ["coevolving", "fixed"]  # two jobs at once: one store, no duplicate
    for condition, run in runs.items():
        run_dir = sweep / "walker" / condition / "seed_0"
        params = run.data.params
        assert (params["robot.name"], params["seed"], params["budget.steps"]) == \
            ("walker", "0", "3000")
        assert params["es.pairs"] == "5" and params["logger.name"] == "mlflow"
        assert len(params) == len(tracking.flat_params(load_json(run_dir / "provenance.json")
                                                       ["config"]))
        assert run.info.status == "FINISHED"
        assert run.info.run_name == f"walker/{condition}/seed_0"
        assert run.data.tags["coevolve.run_dir"] == str(run_dir.resolve())
        assert load_json(run_dir / tracking.TRACKING_FILE)["run_id"] == run.info.run_id
        for key in ("best_post_eval", "post_eval", "fitness_mean", "steps_per_second"):
            assert _history(store, run.info.run_id, key) == _as_logged(run_dir, key), key
        final = load_json(run_dir / "final.json")
        assert run.data.metrics["final_mean"] == final["mean"]
        assert _history(store, run.info.run_id, "final_std") == [(final["steps"], final["std"])]
        artifacts = {a.path for a in _client(store).list_artifacts(run.info.run_id)}
        assert artifacts == {"best_body.json", "best_body.png", "final.json"}
        body = _client(store).download_artifacts(run.info.run_id, "best_body.json",
                                                 str(tmp_path / condition))
        assert json.loads(Path(body).read_text()) == load_json(run_dir / "best_body.json")


@pytest.mark.slow
def test_tracking_changes_no_result_and_catches_up_on_a_run_begun_without_it(store, tmp_path):
    """A run tracked from its second half (begun with logger=none, extended with logger=mlflow)
    computes what an untracked run does, and MLflow gets its whole history."""
    plain_dir, tracked_dir = tmp_path / "plain", tmp_path / "tracked"
    run_inprocess(plain_dir, ["condition=coevolving", *RUN])
    run_inprocess(tracked_dir, ["condition=coevolving", *RUN, "budget.steps=1500"])
    assert not (tracked_dir / tracking.TRACKING_FILE).exists()
    run_inprocess(tracked_dir, ["condition=coevolving", *RUN, "logger=mlflow",
                                f"logger.tracking_uri={store}", "logger.experiment=same"])
    assert_same_results(plain_dir, tracked_dir)
    assert not (plain_dir / tracking.TRACKING_FILE).exists()
    (run,) = _runs(store, "same")
    for key in ("best_post_eval", "fitness_best"):
        assert _history(store, run.info.run_id, key) == _as_logged(tracked_dir, key), key
    variation = [(int(r["steps"]), float(r["control_variation"]))
                 for r in read_table(tracked_dir / "variation.csv")[1]]
    assert variation and _history(store, run.info.run_id, "control_variation") == variation


@pytest.mark.slow
def test_a_killed_run_resumes_into_the_same_mlflow_run(store, tmp_path):
    """SIGKILL mid-run (the tracker's queue cut short too), then the same command with a larger
    budget: one MLflow run, whose history is the run's generations.csv, each step once."""
    run_dir = tmp_path / "run"
    args = ["condition=coevolving", *RUN, "logger=mlflow", f"logger.tracking_uri={store}",
            "logger.experiment=resume", "run.checkpoint_seconds=0"]
    proc = start_cli(run_dir, args)
    wait_for_rows(proc, run_dir, 3)
    kill_group(proc)
    assert not (run_dir / "final.json").exists()
    first = load_json(run_dir / tracking.TRACKING_FILE)["run_id"]
    done = run_cli(run_dir, [*args, "budget.steps=4500"])
    assert done.returncode == 0, output(done)[-3000:]
    assert "mlflow: continuing run" in output(done)
    (run,) = _runs(store, "resume")
    assert run.info.run_id == first and run.info.status == "FINISHED"
    for key in ("best_post_eval", "generation", "fitness_mean"):
        history = _history(store, first, key)
        assert [s for s, _ in history] == sorted({s for s, _ in history}), "a step logged twice"
        assert history == _as_logged(run_dir, key), key
    # MLflow parameters are fixed once logged: the larger budget is a tag
    assert run.data.params["budget.steps"] == "3000"
    assert run.data.tags["now/budget.steps"] == "4500"
    assert len(without_wall_clock(generations(run_dir))) == len(_history(store, first, "episodes"))


@pytest.mark.slow
def test_a_tracker_that_fails_never_stops_the_run(tmp_path, caplog):
    run_dir = tmp_path / "run"
    result = run_inprocess(run_dir, [*RUN, "logger=mlflow",
                                     "logger.tracking_uri=sqlite:////proc/no/such/mlflow.db"])
    assert result["status"] == "finished"
    assert "mlflow: start failed" in caplog.text and "goes on without tracking" in caplog.text
    assert (run_dir / "final.json").exists() and not (run_dir / tracking.TRACKING_FILE).exists()
    assert "mlflow" in sys.modules
