"""Resume (docs/evolution.md, Checkpoints and resume): a run SIGKILLed at any moment and started
again with the same command ends with the same results as if it had never stopped; a finished run
started again does nothing.

Everything here is a real `python -m coevolve` process (with spawned workers) killed with SIGKILL
through its process group, exactly as a cluster's OOM killer or a pre-emption would.
"""

from __future__ import annotations

import json
import random
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    SMALL,
    assert_same_results,
    generations,
    group_members,
    kill_group,
    load_json,
    load_npz,
    output,
    rows_written,
    run_cli,
    start_cli,
    wait_for_rows,
)

# ~14 generations of ~420 steps (10 candidates + centroid + 3 post-evaluation episodes)
RUN = ["robot=walker", "condition=coevolving", "seed=2", "budget.steps=6000", *SMALL,
       "brain.normaliser_fraction=0.2",
       "run.variation_every=1000"]
RESULT_FILES = ("generations.csv", "variation.csv", "final.json", "best.npz", "best_body.json",
                "checkpoint.npz", "provenance.json")


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The same run, never interrupted (one worker, checkpoint every generation)."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    done = run_cli(run_dir, [*RUN, "run.checkpoint_seconds=0"])
    assert done.returncode == 0, output(done)[-3000:]
    assert len(generations(run_dir)) >= 8
    return run_dir


def _kill(proc, run_dir: Path) -> int:
    """SIGKILL the run and its workers; check it died unfinished; return the rows on disk."""
    kill_group(proc)
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    deadline = time.monotonic() + 10
    while group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert group_members(proc.pid) == [], "workers survived the kill of their process group"
    assert not (run_dir / "final.json").exists()
    assert load_json(run_dir / "provenance.json")["status"] == "running"
    return rows_written(run_dir)


@pytest.mark.slow
def test_sigkill_after_checkpoints_and_at_a_random_moment_resumes_to_the_same_run(
        reference, tmp_path):
    rng = random.Random()
    delay = rng.uniform(0.0, 0.12)
    run_dir = tmp_path / "run"
    command = [*RUN, "run.checkpoint_seconds=0", "evaluation.workers=2"]

    proc = start_cli(run_dir, command)
    wait_for_rows(proc, run_dir, 3)
    rows = _kill(proc, run_dir)
    assert rows >= 3
    checkpoint = load_npz(run_dir / "checkpoint.npz")
    assert not bool(checkpoint["finished"])
    assert int(checkpoint["es_generation"]) >= rows - 1  # checkpointed every generation
    # as if the kill had cut the next row short (the page cache keeps what was written)
    next_row = (reference / "generations.csv").read_text().split("\n")[rows + 1]
    with open(run_dir / "generations.csv", "a") as f:
        f.write(next_row[: len(next_row) - 3])

    # the same command again; once it has made progress, kill it at a random moment
    proc = start_cli(run_dir, command)
    wait_for_rows(proc, run_dir, rows + 1)
    time.sleep(delay)
    _kill(proc, run_dir)

    done = run_cli(run_dir, command)
    assert done.returncode == 0, output(done)[-3000:]
    assert "resuming at generation" in output(done)
    try:
        assert_same_results(reference, run_dir)
    except AssertionError as err:
        raise AssertionError(f"first kill after {rows} rows, second {delay:.3f} s after row "
                             f"{rows + 1}: {err}") from err
    prov = load_json(run_dir / "provenance.json")
    assert prov["status"] == "finished" and prov["error"] is None
    assert len(prov["resumes"]) == 2
    assert prov["steps_done"] == int(generations(reference)[-1]["steps"])


@pytest.mark.slow
def test_sigkill_before_any_checkpoint_resumes_to_the_same_run(reference, tmp_path):
    run_dir = tmp_path / "run"
    command = [*RUN, "evaluation.workers=1"]  # checkpoint_seconds 60: none before the kill
    proc = start_cli(run_dir, command)
    wait_for_rows(proc, run_dir, 2)
    _kill(proc, run_dir)
    assert not (run_dir / "checkpoint.npz").exists()
    done = run_cli(run_dir, command)
    assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(reference, run_dir)


def _snapshot(run_dir: Path) -> dict[str, tuple[bytes, int]]:
    return {name: ((run_dir / name).read_bytes(), (run_dir / name).stat().st_mtime_ns)
            for name in RESULT_FILES}


def test_a_finished_run_started_again_does_nothing_and_says_so(reference):
    before = _snapshot(reference)
    start = time.monotonic()
    done = run_cli(reference, [*RUN, "run.checkpoint_seconds=0"])
    elapsed = time.monotonic() - start
    assert done.returncode == 0, output(done)[-3000:]
    assert "is already finished" in output(done) and "nothing to do" in output(done)
    assert elapsed < 10, f"took {elapsed:.1f} s to do nothing"
    assert _snapshot(reference) == before
    # Hydra rewrote .hydra/ for this invocation; the run's own record is put back
    overrides = (reference / ".hydra" / "overrides.yaml").read_text()
    assert "run.checkpoint_seconds=0" in overrides and "budget.steps=6000" in overrides


def test_killed_after_the_final_checkpoint_before_provenance_said_finished(reference, tmp_path):
    """The window between the engine's last checkpoint (finished) and provenance.json's update:
    final.json is complete; started again, the run must finish (not fail)."""
    run_dir = tmp_path / "run"
    _copy_run(reference, run_dir)
    prov = load_json(run_dir / "provenance.json")
    prov |= {"status": "running", "ended": None}
    (run_dir / "provenance.json").write_text(json.dumps(prov))
    before = {n: (run_dir / n).read_bytes() for n in RESULT_FILES if n != "provenance.json"}
    done = run_cli(run_dir, [*RUN, "run.checkpoint_seconds=0"])
    assert done.returncode == 0, output(done)[-3000:]
    assert load_json(run_dir / "provenance.json")["status"] == "finished"
    assert {n: (run_dir / n).read_bytes() for n in before} == before


def test_killed_during_the_final_retest_redoes_it_identically(reference, tmp_path):
    """Killed after the budget was spent and checkpointed, before the re-test was recorded."""
    run_dir = tmp_path / "run"
    _copy_run(reference, run_dir)
    state = load_npz(run_dir / "checkpoint.npz")
    state["finished"] = np.array(False)
    np.savez(run_dir / "checkpoint.npz", **state)
    (run_dir / "final.json").unlink()
    prov = load_json(run_dir / "provenance.json")
    prov |= {"status": "running", "ended": None}
    (run_dir / "provenance.json").write_text(json.dumps(prov))
    done = run_cli(run_dir, [*RUN, "run.checkpoint_seconds=0"])
    assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(reference, run_dir)
    assert load_json(run_dir / "provenance.json")["status"] == "finished"


def _copy_run(src: Path, dst: Path) -> None:
    shutil.copytree(src, dst)
    # the copy is a run in its own right: its .hydra record moves with it
    assert (dst / ".hydra" / "config.yaml").exists()


@pytest.mark.slow
def test_a_run_resumes_on_the_other_episode_loop_to_the_same_results(reference, tmp_path):
    """world.loop changes how fast a run goes, never what it computes: a run killed on the
    Python loop and resumed on the compiled one (the default) ends as the run never stopped."""
    run_dir = tmp_path / "run"
    proc = start_cli(run_dir, [*RUN, "run.checkpoint_seconds=0", "evaluation.workers=1",
                               "world.loop=python"])
    wait_for_rows(proc, run_dir, 3)
    _kill(proc, run_dir)
    done = run_cli(run_dir, [*RUN, "run.checkpoint_seconds=0", "evaluation.workers=1"])
    assert done.returncode == 0, output(done)[-3000:]
    assert "resuming at generation" in output(done)
    assert_same_results(reference, run_dir)
