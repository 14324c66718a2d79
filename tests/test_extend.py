"""Runs that grow (issue 10, step 1): the same command with a larger `budget.steps` continues a
finished or interrupted run, and its rows are those of a run started with the larger budget; a
budget below what a run has done is refused; provenance records each extension; a sweep resumes
across an extension."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import (
    ROOT,
    SMALL,
    assert_same_results,
    cli_env,
    generations,
    kill_group,
    load_json,
    load_npz,
    output,
    run_cli,
    start_cli,
    wait_for_rows,
)

pytestmark = pytest.mark.slow

RUN = ["robot=walker", "condition=coevolving", "seed=5", *SMALL, "run.variation_every=700",
       "run.checkpoint_seconds=0"]
N = 1500


def _finished(tmp_path_factory, budget: int) -> Path:
    run_dir = tmp_path_factory.mktemp(f"to_{budget}") / "run"
    done = run_cli(run_dir, [*RUN, f"budget.steps={budget}"])
    assert done.returncode == 0, output(done)[-3000:]
    return run_dir


@pytest.fixture(scope="module")
def to_2n(tmp_path_factory) -> Path:
    """The run started with the larger budget."""
    return _finished(tmp_path_factory, 2 * N)


@pytest.fixture(scope="module")
def to_n(tmp_path_factory) -> Path:
    return _finished(tmp_path_factory, N)


def test_a_finished_run_extended_to_2n_equals_a_run_to_2n(to_n, to_2n, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(to_n, run_dir)
    final_n = load_json(run_dir / "final.json")
    assert final_n["budget_steps"] == N

    done = run_cli(run_dir, [*RUN, f"budget.steps={2 * N}"])
    assert done.returncode == 0, output(done)[-3000:]
    assert "extending the finished run" in output(done)
    assert_same_results(run_dir, to_2n)
    assert load_json(run_dir / "final_history.json") == [final_n]  # the earlier re-test, kept

    prov = load_json(run_dir / "provenance.json")
    assert prov["status"] == "finished" and prov["budget_steps"] == 2 * N
    assert prov["config"]["budget"]["steps"] == 2 * N
    [ext] = prov["extensions"]
    assert (ext["from_budget"], ext["to_budget"], ext["was_finished"]) == (N, 2 * N, True)
    assert ext["steps_done"] == final_n["steps"]
    saved = (run_dir / ".hydra" / "config.yaml").read_text()
    assert f"steps: {2 * N}" in saved  # repeating the run from its record repeats it to 2N

    again = run_cli(run_dir, [*RUN, f"budget.steps={2 * N}"])
    assert again.returncode == 0 and "already finished" in output(again)


def test_the_analysis_at_a_milestone_is_the_analysis_before_the_extension(to_n, tmp_path):
    """`--budget N` on a run extended to 2N gives the very tables the run gave when it finished
    N: a study's report holds while its runs grow."""
    from analysis import load
    from analysis.claims import claims_table
    from analysis.context import Options
    from analysis.pipeline import compute
    from analysis.report import stats_table

    def tables(dirs, milestone=None):
        ctx = compute(load.load(dirs, milestone), Options(resamples=200, curve_resamples=20,
                                                          budget=milestone))
        return (stats_table(ctx).to_csv(), ctx.groups.to_csv(), claims_table(ctx).to_csv(),
                ctx.curves.to_csv(), ctx.selection.included[["seed", "final_retest",
                                                             "last_steps"]].to_csv())

    before = tmp_path / "before" / "walker" / "coevolving" / "seed_5"
    shutil.copytree(to_n, before)
    extended = tmp_path / "after" / "walker" / "coevolving" / "seed_5"
    shutil.copytree(to_n, extended)
    done = run_cli(extended, [*RUN, f"budget.steps={2 * N}"])
    assert done.returncode == 0, output(done)[-3000:]
    assert tables([tmp_path / "after"], N) == tables([tmp_path / "before"])
    assert tables([tmp_path / "before"], N) == tables([tmp_path / "before"])
    # the best individual of N is kept when the extension replaces it: Figure 5 and the
    # showcase of the milestone draw it
    for name in ("best.npz", "best_body.json"):
        assert (extended / "milestones" / str(N) / name).read_bytes() == (before / name
                                                                          ).read_bytes()
    from analysis import bodies, showcase

    def bodies_at(dirs, milestone=None):
        ctx = compute(load.load(dirs, milestone), Options(resamples=20, curve_resamples=5,
                                                          budget=milestone))
        return [(e["seed"], e["post_eval"], e["genes"].tolist())
                for e in bodies._entries(ctx, "walker", [])]

    assert bodies_at([tmp_path / "after"], N) == bodies_at([tmp_path / "before"])
    for where, milestone in (("after", N), ("before", None)):
        argv = [str(tmp_path / where), "--out", str(tmp_path / f"show_{where}")]
        assert showcase.main(argv + ([] if milestone is None else ["--budget", str(N)])) == 0
    shown = {w: pd.read_csv(tmp_path / f"show_{w}" / "episodes.csv").drop(columns="path")
             for w in ("after", "before")}
    assert shown["after"].equals(shown["before"]) and shown["after"]["matches_final_json"].all()
    # extended before the best individual of then was kept: drawn neither in Figure 5 nor in
    # the showcase, whose drawings of the milestone stay as they are
    early = tmp_path / "early" / "walker" / "coevolving" / "seed_5"
    shutil.copytree(extended, early)
    shutil.rmtree(early / "milestones")
    later = load_npz(early / "best.npz")  # as if the extension had found a better individual
    np.savez(early / "best.npz", **(later | {"post_eval": later["post_eval"] + 1.0}))
    notes: list[str] = []
    ctx = compute(load.load([tmp_path / "early"], N), Options(resamples=20, curve_resamples=5,
                                                             budget=N))
    assert bodies._entries(ctx, "walker", notes) == []
    assert "best.npz is a later best individual" in notes[0]
    kept = tmp_path / "show_early"
    assert showcase.main([str(tmp_path / "early"), "--out", str(kept), "--budget", str(N)]) == 0
    assert not kept.exists()
    # a milestone the run never finished leaves it out, saying why, and cut at the milestone:
    # its rows, steps and wall clock past it are not the run as it stood then
    data = load.load([tmp_path / "after"], 1.5 * N)
    runs = data.runs
    assert runs["status"].tolist() == ["unfinished"]
    assert "not finished at the 2,250-step milestone" in runs["reason"].iloc[0]
    rows = generations(extended)
    upto = [float(r["steps"]) for r in rows if float(r["steps"]) <= 1.5 * N]
    assert data.generations["steps"].tolist() == upto and len(upto) < len(rows)
    assert runs["steps_done"].iloc[0] == upto[-1] and runs["last_steps"].iloc[0] == upto[-1]
    assert (data.variation["steps"] <= 1.5 * N).all()
    # a damaged record of the milestone leaves the run out and is said among the problems
    (extended / "final_history.json").write_text("[{")
    data = load.load([tmp_path / "after"], N)
    assert data.runs["problem"].str.contains("final_history.json").all()
    assert any("final_history.json" in p for p in data.problems)


def test_an_interrupted_run_resumed_with_a_larger_budget_equals_a_run_to_it(to_2n, tmp_path):
    run_dir = tmp_path / "run"
    proc = start_cli(run_dir, [*RUN, f"budget.steps={N}"])
    wait_for_rows(proc, run_dir, 2)
    kill_group(proc)
    done = run_cli(run_dir, [*RUN, f"budget.steps={2 * N}"])
    assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(run_dir, to_2n)
    [ext] = load_json(run_dir / "provenance.json")["extensions"]
    assert (ext["from_budget"], ext["to_budget"], ext["was_finished"]) == (N, 2 * N, False)
    assert not (run_dir / "final_history.json").exists()  # it had no final to keep


def test_a_pre_evolved_run_keeps_its_body_when_its_source_grows(to_n, tmp_path):
    """The body is frozen for the whole run: a resumed or extended pre-evolved run used to
    re-read its source's best body, which changes when the source is extended."""
    source, as_it_was = tmp_path / "source", tmp_path / "source_at_n"
    shutil.copytree(to_n, source)
    shutil.copytree(to_n, as_it_was)
    pre = [o for o in RUN if not o.startswith("condition=")] + ["condition=pre_evolved"]
    run_dir = tmp_path / "pre"
    done = run_cli(run_dir, [*pre, f"condition.source={source}", f"budget.steps={N}"])
    assert done.returncode == 0, output(done)[-3000:]
    done = run_cli(source, [*RUN, f"budget.steps={10 * N}"])  # the source goes on
    assert done.returncode == 0, output(done)[-3000:]
    body_then = load_json(as_it_was / "best_body.json")["genes"]
    assert load_json(source / "best_body.json")["genes"] != body_then  # else nothing to catch

    done = run_cli(run_dir, [*pre, f"condition.source={source}", f"budget.steps={2 * N}"])
    assert done.returncode == 0, output(done)[-3000:]
    reference = tmp_path / "reference"  # a run to 2N from the body the run started with
    done = run_cli(reference, [*pre, f"condition.source={as_it_was}", f"budget.steps={2 * N}"])
    assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(run_dir, reference)
    assert load_json(run_dir / "provenance.json")["source"]["genes"] == body_then


@pytest.mark.parametrize("stopped", ["before provenance said so", "before its first generation"])
def test_an_extension_stopped_early_lets_the_earlier_command_finish_the_run_again(
        stopped, to_n, tmp_path):
    """An extension moves final.json into final_history.json before its first new generation;
    stopped there, the run's earlier command used to fail ("final.json is missing")."""
    from coevolve.records import RunRecorder

    run_dir = tmp_path / "run"
    shutil.copytree(to_n, run_dir)
    RunRecorder.supersede_final_in(run_dir)  # the extension's first step, then a kill
    if stopped == "before its first generation":  # provenance already says the larger budget
        prov = load_json(run_dir / "provenance.json")
        prov |= {"status": "failed", "budget_steps": 2 * N,
                 "error": "interrupted (KeyboardInterrupt: ); the same command resumes it"}
        (run_dir / "provenance.json").write_text(json.dumps(prov))
    done = run_cli(run_dir, [*RUN, f"budget.steps={N}"])
    assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(run_dir, to_n)
    assert not (run_dir / "final_history.json").exists()
    prov = load_json(run_dir / "provenance.json")
    assert (prov["status"], prov["budget_steps"]) == ("finished", N)


def test_a_budget_below_what_the_run_has_done_is_refused_and_nothing_is_touched(to_n, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(to_n, run_dir)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()
              and p.suffix != ".log" and p.name != ".lock"}
    done = run_cli(run_dir, [*RUN, "budget.steps=600"])
    assert done.returncode != 0
    text = output(done)
    assert "budget.steps=600 is below the" in text and "can only grow" in text
    assert "Traceback" not in text
    after = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()
             and p.suffix != ".log" and p.name != ".lock"}
    assert after == before


def test_a_budget_the_last_generation_already_reaches_is_already_finished(to_n, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(to_n, run_dir)
    done_steps = int(generations(run_dir)[-1]["steps"])
    assert done_steps > N
    done = run_cli(run_dir, [*RUN, f"budget.steps={done_steps}"])
    assert done.returncode == 0 and "already finished" in output(done), output(done)[-2000:]
    assert "extensions" not in load_json(run_dir / "provenance.json")


def test_a_sweep_resumes_across_an_extension(tmp_path):
    sweep_dir = tmp_path / "multirun"
    grid = ["-m", "robot=walker", "condition=fixed,coevolving", "seed=0", *SMALL,
            "evaluation.workers=1", f"hydra.sweep.dir={sweep_dir}"]

    def sweep(budget: int) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "coevolve", *grid, f"budget.steps={budget}"],
                              cwd=ROOT, env=cli_env(), capture_output=True, text=True,
                              timeout=300)

    first = sweep(N)
    assert first.returncode == 0, output(first)[-3000:]
    grown = sweep(2 * N)
    assert grown.returncode == 0, output(grown)[-3000:]
    assert "2 jobs: 2 extended" in grown.stdout, grown.stdout
    for condition in ("fixed", "coevolving"):
        prov = load_json(sweep_dir / "walker" / condition / "seed_0" / "provenance.json")
        assert prov["status"] == "finished" and prov["budget_steps"] == 2 * N
