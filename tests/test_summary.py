"""One reader of a run's state (issue 19): `rundir.run_summary`, and the tools that put their own
rule on it (status, provenance review, analysis) saying the same thing about the same runs."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import cli_env

from analysis import load
from analysis.synthetic import write_run
from coevolve import provenance, rundir, status

OLD, NEW = "1111111111aaaa", "2222222222bbbb"


def _prov(run_dir: Path, **changes) -> None:
    path = run_dir / rundir.PROVENANCE
    path.write_text(json.dumps(json.loads(path.read_text()) | changes))


@pytest.fixture
def sweep(tmp_path) -> Path:
    """walker/fixed: seed 0 finished, 1 failed, 2 said finished without final.json, 3 running
    (nobody holds it), 4 finished and resumed under other code."""
    root = tmp_path / "sweep"
    fixed = root / "walker" / "fixed"
    write_run(fixed / "seed_0", condition="fixed", seed=0, commit=OLD, rng=0)
    write_run(fixed / "seed_1", condition="fixed", seed=1, commit=OLD, status="failed",
              error="RuntimeError: NaN in observations", rng=1)
    write_run(fixed / "seed_2", condition="fixed", seed=2, commit=OLD, write_final=False, rng=2)
    write_run(fixed / "seed_3", condition="fixed", seed=3, commit=OLD, status="running",
              fraction_done=0.5, rng=3)
    write_run(fixed / "seed_4", condition="fixed", seed=4, commit=OLD, rng=4)
    _prov(fixed / "seed_4", resumes=[{"git": {"commit": NEW, "dirty": False}}])
    return root


def test_the_summary_gives_identity_state_last_row_config_and_code_versions(sweep):
    run = rundir.run_summary(sweep / "walker" / "fixed" / "seed_4")
    assert (run.robot, run.condition, run.seed, run.budget) == ("walker", "fixed", 4, 1_000_000)
    assert run.state == rundir.FINISHED and run.reason is None and run.error is None
    assert run.last["steps"] == run.generations["steps"].iloc[-1] > 1_000_000
    assert run.flat_config["robot.name"] == "walker" and "robot" not in run.flat_config
    assert run.commit == OLD and run.commits == (OLD, NEW)
    assert run.problems == () and run.disagreements == ()
    failed = rundir.run_summary(sweep / "walker" / "fixed" / "seed_1")
    assert failed.state == rundir.FAILED
    assert failed.error == "RuntimeError: NaN in observations"
    said = rundir.run_summary(sweep / "walker" / "fixed" / "seed_2")
    assert said.recorded == "finished" and said.state == rundir.UNFINISHED
    assert said.reason == "provenance says finished but final.json is missing"


def test_a_running_run_says_how_far_its_rows_go_not_the_zero_it_started_with(sweep):
    """A run records steps_done in provenance.json when it starts (0), stops or finishes; while
    it runs, its rows are how far it has got, and that is what its reason says, in the summary
    and at an analysis milestone it has not reached (a running cheetah read "0 steps")."""
    run_dir = sweep / "walker" / "fixed" / "seed_3"
    _prov(run_dir, steps_done=0)  # what the runner writes as a run starts
    run = rundir.run_summary(run_dir)
    steps = int(run.generations["steps"].iloc[-1])
    assert steps > 0 and run.steps_done == steps
    assert run.reason == f"status 'running', {steps:,} of 1,000,000 steps"
    data = load.load([sweep], 2_000_000)
    reason = data.runs.set_index("seed").loc[3, "reason"]
    assert reason == (f"not finished at the 2,000,000-step milestone (status 'running', "
                      f"{steps:,} of 1,000,000 steps)")


def test_a_damaged_file_is_a_problem_of_the_summary_never_an_exception(sweep):
    run_dir = sweep / "walker" / "fixed" / "seed_0"
    (run_dir / rundir.FINAL).write_text("{not json")
    run = rundir.run_summary(run_dir)
    assert run.final is None and run.state == rundir.UNFINISHED
    assert len(run.problems) == 1 and run.problems[0].startswith(f"{run_dir / rundir.FINAL}: ")
    assert run.robot == "walker"  # the rest is read all the same


def test_status_provenance_and_analysis_say_the_same_state(sweep):
    by_seed = {r.seed: r.state for r in status.collect([sweep])}
    assert by_seed == {0: "finished", 1: "failed", 2: "interrupted", 3: "interrupted",
                       4: "finished"}
    rows, _, warnings = provenance.review([sweep])
    shown = {r["seed"]: r["status"] for r in rows}
    assert shown == {0: "finished", 1: "failed", 2: "finished?", 3: "running", 4: "finished"}
    data = load.load([sweep])
    analysed = dict(zip(data.runs["seed"], data.runs["status"], strict=True))
    assert analysed == {0: "finished", 1: "failed", 2: "unfinished", 3: "unfinished",
                        4: "finished"}


def test_the_code_versions_warning_is_one_rule(sweep):
    assert rundir.versions_warning([OLD, OLD, None]) == (
        "runs come from 2 code versions (1111111111 ×2, unknown ×1)")
    assert rundir.versions_warning([OLD, OLD]) is None
    # provenance review counts the code a run was resumed under; analysis the code it started
    # under (its runs table's commit): the same sentence, over what each counts
    _, _, warnings = provenance.review([sweep])
    assert "runs come from 2 code versions (1111111111 ×5, 2222222222 ×1)" in warnings
    assert not [w for w in load.group_warnings(load.load([sweep]).runs) if "code versions" in w]


def test_the_run_directory_package_imports_nothing_above_it():
    """The engine writes its checkpoint through rundir, so rundir may not import the engine, the
    config or any tool that reads runs (that would be a loop)."""
    code = ("import sys, coevolve.rundir; print(sorted(m for m in sys.modules "
            "if m.startswith(('coevolve', 'analysis'))))")
    out = subprocess.run([sys.executable, "-c", code], env=cli_env(), capture_output=True,
                         text=True, timeout=60, check=True).stdout
    loaded = set(ast.literal_eval(out))
    assert {m for m in loaded if not m.startswith("coevolve.rundir")} <= {"coevolve"}, loaded
