"""python -m coevolve.status: the state of every run of a campaign from its directories alone
(finished, running, interrupted, failed, pending), stale locks included, and its projected end."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest
from helpers import (
    ROOT,
    SMALL,
    cli_env,
    kill_group,
    output,
    start_cli,
    wait_for_rows,
)

from analysis.synthetic import write_run
from coevolve import lock, status

pytestmark = pytest.mark.slow


def _row(text: str, seed: int, condition: str = "fixed") -> str:
    [line] = [ln for ln in text.splitlines()
              if ln.split()[:3] == ["walker", condition, str(seed)]]
    return line


def test_status_of_finished_running_interrupted_failed_and_stale_runs(tmp_path):
    sweep = tmp_path / "sweep"
    base = sweep / "walker" / "fixed"
    write_run(base / "seed_0", seed=0, condition="fixed", budget_steps=10_000, n_generations=20)
    write_run(base / "seed_1", seed=1, condition="fixed", budget_steps=10_000, n_generations=20,
              status="failed", error="RuntimeError: the node caught fire", fraction_done=0.5)
    write_run(base / "seed_2", seed=2, condition="fixed", budget_steps=10_000, n_generations=20,
              status="running", fraction_done=0.5)  # killed: provenance still says running
    stale = write_run(base / "seed_3", seed=3, condition="fixed", budget_steps=10_000,
                      n_generations=20, status="running", fraction_done=0.5)
    (stale / ".lock").write_text("pid 4242 on node-gone since 2026-01-01T00:00:00+00:00\n")
    old = time.time() - 3600
    for f in stale.iterdir():
        os.utime(f, (old, old))
    fresh = write_run(base / "seed_4", seed=4, condition="fixed", budget_steps=10_000,
                      n_generations=20, status="running", fraction_done=0.5)
    (fresh / ".lock").write_text("pid 4242 on node-7 since 2026-01-01T00:00:00+00:00\n")

    running = sweep / "walker" / "coevolving" / "seed_0"  # a real run, holding its lock here
    proc = start_cli(running, ["robot=walker", "condition=coevolving", "budget.steps=10000000",
                               *SMALL])
    try:
        wait_for_rows(proc, running, 3)
        text = status.render(status.collect([sweep]), [sweep])
        live = _row(text, 0, "coevolving").split()
        assert live[3] == "running" and float(live[8]) > 0  # steps/s
        assert ":" in live[9]  # an ETA
    finally:
        kill_group(proc)
    assert _row(text, 0).split()[3] == "finished"
    assert "failed" in _row(text, 1) and "the node caught fire" in _row(text, 1)
    assert _row(text, 2).split()[3] == "interrupted"
    assert _row(text, 3).split()[3] == "interrupted"  # a lost node's lock, an hour quiet
    assert _row(text, 4).split()[3] == "running"  # another host's lock, still writing
    totals = text.split("\n\n")[1]  # per robot and condition
    assert "1 running, 2 interrupted, 1 failed, 1 finished" in totals
    assert "campaign:" in text and "steps to go at" in text

    # killed: its lock file stays behind, but nobody holds it any more
    after = status.render(status.collect([sweep]), [sweep])
    assert _row(after, 0, "coevolving").split()[3] == "interrupted"


def test_a_stopped_run_says_what_stopped_it_and_a_requeued_one_is_requeued(tmp_path):
    """Runs a stop signal ended: interrupted, with the signal and the steps kept; one whose job
    was put back in the job system's queue is requeued (it continues by itself)."""
    base = tmp_path / "sweep" / "walker" / "fixed"
    stops = {0: [{"signal": "SIGTERM", "steps_done": 1234, "requeued": False}],
             1: [{"signal": "SIGUSR2", "steps_done": 500, "requeued": True},
                 {"signal": "SIGUSR2", "steps_done": 2345, "requeued": True}]}
    for seed, stopped in stops.items():
        run = write_run(base / f"seed_{seed}", seed=seed, condition="fixed",
                        budget_steps=10_000, n_generations=20, status="interrupted",
                        fraction_done=0.5)
        prov = json.loads((run / "provenance.json").read_text())
        (run / "provenance.json").write_text(json.dumps(prov | {"interruptions": stopped}))
    text = status.render(status.collect([tmp_path / "sweep"]), [tmp_path / "sweep"])
    assert _row(text, 0).split()[3] == "interrupted" and "SIGTERM at 1,234 steps" in _row(text, 0)
    assert _row(text, 1).split()[3] == "requeued", text
    assert "SIGUSR2 at 2,345 steps, requeued" in _row(text, 1)
    assert "1 requeued, 1 interrupted" in text.split("\n\n")[1]


def test_jobs_not_started_are_pending_and_other_configs_are_marked(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "coevolve", "-m", "robot=walker", "condition=fixed",
           "seed=0,1,2", "budget.steps=300", *SMALL, "evaluation.workers=1",
           f"hydra.sweep.dir={sweep}"]
    done = subprocess.run(cmd, cwd=ROOT, env=cli_env(), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, output(done)[-2000:]
    shutil.rmtree(sweep / "walker" / "fixed" / "seed_2")  # as if its job had not started
    other = sweep / "walker" / "fixed" / "seed_9"  # another experiment in the same tree
    shutil.copytree(sweep / "walker" / "fixed" / "seed_1", other)
    prov = json.loads((other / "provenance.json").read_text())
    prov["seed"] = prov["config"]["seed"] = 9
    prov["config"]["es"]["sigma"] = 0.5
    (other / "provenance.json").write_text(json.dumps(prov))
    older = sweep / "walker" / "fixed" / "seed_7"  # made before a field with a None default
    shutil.copytree(sweep / "walker" / "fixed" / "seed_1", older)
    prov = json.loads((older / "provenance.json").read_text())
    prov["seed"] = prov["config"]["seed"] = 7
    assert prov["config"]["condition"].pop("source") is None
    (older / "provenance.json").write_text(json.dumps(prov))
    shown = subprocess.run([sys.executable, "-m", "coevolve.status", str(sweep)], cwd=ROOT,
                           env=cli_env(), capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0, output(shown)[-2000:]
    text = shown.stdout
    assert _row(text, 2).split()[3] == "pending" and "300" in _row(text, 2)
    assert _row(text, 0).split()[3] == _row(text, 1).split()[3] == "finished"
    assert "other config (" in _row(text, 9) and "es.sigma=0.5" in _row(text, 9)
    assert "other config" not in _row(text, 0)
    assert "other config" not in _row(text, 7)  # a key it lacks reads as None, as it was
    # a robot's or a condition's folder of the sweep, and a folder holding sweeps, count the
    # sweep's jobs not started under it (they read only the runs there, so their campaign's
    # end came too soon); named beside the sweep, a job is listed once; a run directory is
    # itself alone
    for dirs in ([sweep / "walker"], [sweep / "walker" / "fixed"], [tmp_path],
                 [sweep, sweep / "walker"]):
        assert _row(status.render(status.collect(dirs), dirs), 2).split()[3] == "pending", dirs
    assert [r.state for r in status.collect([sweep / "walker" / "fixed" / "seed_0"])] == \
        ["finished"]
    # the sweep's latest command gives a larger budget: its finished runs are still to do
    task = (sweep / "multirun.yaml").read_text()
    assert "budget.steps=300" in task
    (sweep / "multirun.yaml").write_text(task.replace("budget.steps=300", "budget.steps=900"))
    stopped = sweep / "walker" / "fixed" / "seed_1"  # a Ctrl-C'd job is recorded as failed
    prov = json.loads((stopped / "provenance.json").read_text())
    prov |= {"status": "failed", "error": "interrupted (KeyboardInterrupt: ); the same command "
             "resumes it"}
    (stopped / "provenance.json").write_text(json.dumps(prov))
    shown = subprocess.run([sys.executable, "-m", "coevolve.status", str(sweep)], cwd=ROOT,
                           env=cli_env(), capture_output=True, text=True, timeout=120)
    text = shown.stdout
    assert _row(text, 0).split()[3] == "pending" and _row(text, 0).split()[5] == "900"
    assert "the sweep extends it from 300 to 900 steps" in _row(text, 0)
    assert _row(text, 1).split()[3] == "failed" and _row(text, 1).split()[5] == "900"
    assert _row(text, 9).split()[3] == "finished"  # not one of the command's jobs
    assert "all 4 runs finished" not in text and "steps to go" in text


def test_no_runs_and_a_missing_directory(tmp_path):
    assert status.render([], [tmp_path]).startswith("no runs under")
    assert status.main([str(tmp_path / "nope")]) == 2


def test_one_finished_run_is_said_in_the_singular(tmp_path):
    write_run(tmp_path / "walker" / "fixed" / "seed_0", condition="fixed", n_generations=5)
    write_run(tmp_path / "two" / "walker" / "fixed" / "seed_1", condition="fixed", seed=1,
              n_generations=5)
    one = status.render(status.collect([tmp_path / "walker"]), [tmp_path / "walker"])
    assert one.splitlines()[-1] == "campaign: 1 run finished"
    both = status.render(status.collect([tmp_path]), [tmp_path])
    assert both.splitlines()[-1] == "campaign: all 2 runs finished"


def test_held_locks_are_read_from_the_kernel_with_their_holder(tmp_path):
    import fcntl

    path = tmp_path / ".lock"
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        st = path.stat()
        assert lock.held()[(os.major(st.st_dev), os.minor(st.st_dev), st.st_ino)] == os.getpid()
    assert (os.major(st.st_dev), os.minor(st.st_dev), st.st_ino) not in lock.held()


def test_durations_read_like_a_clock():
    assert status.duration(3725) == "1:02:05"
    assert status.duration(2 * 86400 + 3600 * 5 + 60) == "2d 05:01"
    assert status.duration(float("nan")) == "-"
