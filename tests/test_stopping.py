"""Stopping well (docs/running.md, "Stopping a run"): SIGTERM and SIGINT end a run quietly (no
traceback from it or its workers, no leaked semaphores), record it `interrupted` with the signal
and the steps kept, say in one line how to continue, exit with 128 + the signal number and leave
no worker behind; the same command then resumes it to the rows of an uninterrupted run.

Real `python -m coevolve` processes: SIGTERM goes to the run's process alone (`kill <pid>`, a
systemd or docker stop of the main process), SIGINT to its whole process group (Ctrl-C in a
terminal reaches every process of the foreground group, the workers included).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest
from helpers import (
    PYTHON,
    SMALL,
    assert_same_results,
    cli_command,
    cli_env,
    group_members,
    kill_group,
    load_json,
    load_npz,
    output,
    rows_written,
    run_cli,
    wait_for_rows,
)

pytestmark = pytest.mark.slow

# ~7 generations of ~420 steps; the default checkpoint_seconds (60) writes no checkpoint before
# the signal: the one the run resumes from is written on the way out
RUN = ["robot=walker", "condition=coevolving", "seed=2", "budget.steps=3000", *SMALL,
       "brain.normaliser_fraction=0.2", "run.variation_every=1000"]
NOISE = ("Traceback", "Error", "leaked", "resource_tracker", "KeyboardInterrupt")


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    done = run_cli(run_dir, RUN)
    assert done.returncode == 0, output(done)[-3000:]
    return run_dir


def as_in_a_terminal() -> None:
    """SIGINT at its default, as in a terminal's foreground job: a suite started in the
    background of a script inherits SIGINT ignored, which a run rightly keeps ignoring."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(run_dir: Path, command: list[str]) -> subprocess.Popen[str]:
    """The run in its own process group, its output kept (the test reads what a user saw)."""
    return subprocess.Popen(cli_command(run_dir, command), cwd=Path(__file__).parents[1],
                            env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, preexec_fn=as_in_a_terminal)


def stop(proc: subprocess.Popen[str], sig: signal.Signals, to_group: bool) -> str:
    """Send `sig`; return what the run printed to its end (at most 60 s later)."""
    if to_group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        kill_group(proc)
        raise AssertionError(f"the run did not stop within 60 s of {sig.name}") from None
    deadline = time.monotonic() + 10
    while group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert group_members(proc.pid) == [], f"workers outlived the run after {sig.name}"
    return out


def check_interrupted(run_dir: Path, out: str, sig: signal.Signals, rc: int) -> dict:
    """The state a stop signal leaves: the exit code, one line, the record; returns the
    interruption recorded."""
    assert rc == 128 + sig, f"exit code {rc} after {sig.name}:\n{out[-3000:]}"
    noise = [line for line in out.splitlines() if any(n in line for n in NOISE)]
    assert not noise, "\n".join(noise)
    said = [line for line in out.splitlines() if "the same command continues it" in line]
    assert len(said) == 1 and f"interrupted by {sig.name}" in said[0], out[-3000:]
    prov = load_json(run_dir / "provenance.json")
    assert prov["status"] == "interrupted" and prov["error"] is None
    (stopped,) = prov["interruptions"]
    assert stopped["signal"] == sig.name and stopped["requeued"] is False
    assert not (run_dir / "final.json").exists()
    return stopped


@pytest.mark.parametrize("sig,workers,to_group", [
    (signal.SIGTERM, 1, False), (signal.SIGTERM, 2, False),
    (signal.SIGINT, 1, True), (signal.SIGINT, 2, True),
], ids=["SIGTERM-1-worker", "SIGTERM-2-workers", "SIGINT-1-worker", "SIGINT-2-workers"])
def test_a_stop_signal_ends_the_run_quietly_and_it_resumes_to_the_same_rows(
        reference, tmp_path, sig, workers, to_group):
    run_dir = tmp_path / "run"
    command = [*RUN, f"evaluation.workers={workers}"]
    proc = start(run_dir, command)
    rows = wait_for_rows(proc, run_dir, 3)
    time.sleep(random.uniform(0.0, 0.1))  # anywhere in a generation
    stopped = check_interrupted(run_dir, stop(proc, sig, to_group), sig, proc.returncode)
    # what is kept is the checkpoint: every generation completed before the signal
    checkpoint = load_npz(run_dir / "checkpoint.npz")
    assert stopped["generation"] == int(checkpoint["es_generation"]) >= rows
    assert stopped["steps_done"] == int(checkpoint["steps"])
    assert load_json(run_dir / "provenance.json")["steps_done"] == stopped["steps_done"]

    done = run_cli(run_dir, command)
    assert done.returncode == 0, output(done)[-3000:]
    assert f"resuming at generation {stopped['generation']}," in output(done)
    assert_same_results(reference, run_dir)
    prov = load_json(run_dir / "provenance.json")
    assert prov["status"] == "finished" and len(prov["resumes"]) == 1
    assert prov["interruptions"] == [stopped]  # the history stays


def test_a_run_stopped_before_its_first_generation(reference, tmp_path):
    run_dir = tmp_path / "run"
    proc = start(run_dir, RUN)
    deadline = time.monotonic() + 60
    while not (run_dir / "provenance.json").exists():  # the run has begun: its record is there
        assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read()
        time.sleep(0.01)
    assert rows_written(run_dir) == 0  # the first generation takes far longer than a poll
    stopped = check_interrupted(run_dir, stop(proc, signal.SIGTERM, False), signal.SIGTERM,
                                proc.returncode)
    assert stopped["steps_done"] == 0 and not (run_dir / "checkpoint.npz").exists()
    done = run_cli(run_dir, RUN)
    assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(reference, run_dir)


# ------------------------------------------------------------------------------- sweeps
SWEEP = ("robot=walker", "condition=fixed,coevolving", "seed=0,1", *SMALL, "evaluation.workers=1")


def start_sweep(sweep_dir: Path, *launcher: str, steps: int = 3000) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [PYTHON, "-m", "coevolve", "-m", *SWEEP, f"budget.steps={steps}", *launcher,
         f"hydra.sweep.dir={sweep_dir}"],
        cwd=sweep_dir.parent, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, start_new_session=True)


# Four jobs at once on 2 cores start seconds apart: when the last wrote its 2nd row the first
# had written 7, about all of a 3000-step run (measured beside a nice-19 job), so a run could
# finish before the signal and the test failed on a busy machine; 12,000 steps (~28 rows) give
# the margin.
@pytest.mark.parametrize("launcher,busy,then,steps", [
    # the basic launcher: the second job runs when stopped, the first is done
    ((), ["walker/fixed/seed_1"], "2 ran, 1 resumed, 1 already finished", 3000),
    (("hydra/launcher=local", "hydra.launcher.n_jobs=2"),  # joblib: two jobs at once
     ["walker/fixed/seed_0", "walker/fixed/seed_1"], "2 ran, 2 resumed", 3000),
    (("hydra/launcher=submitit_local", "hydra.launcher.cpus_per_task=1",  # all four at once
      "hydra.launcher.timeout_min=5"), [f"walker/{c}/seed_{s}" for c in ("fixed", "coevolving")
                                        for s in (0, 1)], "4 resumed", 12_000),
], ids=["basic", "joblib", "submitit_local"])
def test_sigterm_to_a_sweep_stops_its_running_jobs_and_starts_no_other(tmp_path, launcher,
                                                                       busy, then, steps):
    """SIGTERM to the sweep's command alone: each job running then records its run interrupted
    (a joblib driver passes the signal on to its jobs' processes and waits for them); no other
    job starts; the summary says what stopped it and which runs; exit 143. The same command
    then finishes the sweep."""
    sweep_dir = tmp_path / "multirun"
    proc = start_sweep(sweep_dir, *launcher, steps=steps)
    for name in busy:
        wait_for_rows(proc, sweep_dir / name, 2, timeout=120)
    out = stop(proc, signal.SIGTERM, to_group=False)
    assert proc.returncode == 128 + signal.SIGTERM, out[-3000:]
    noise = [line for line in out.splitlines() if any(n in line for n in NOISE)]
    assert not noise, "\n".join(noise)
    assert "stopped by SIGTERM before all its jobs reported" in out, out[-3000:]
    for name in busy:
        assert load_json(sweep_dir / name / "provenance.json")["status"] == "interrupted"
        assert f"INTERRUPTED {name}: SIGTERM at " in out, out[-3000:]
    started = {str(r.parent.relative_to(sweep_dir))
               for r in sweep_dir.glob("*/*/seed_*/provenance.json")}
    if len(busy) < 4:  # the coevolving runs come after: none started
        assert not any(name.startswith("walker/coevolving") for name in started), started

    again = start_sweep(sweep_dir, *launcher, steps=steps)
    out, _ = again.communicate(timeout=300)
    assert again.returncode == 0, out[-3000:]
    assert f"4 jobs: {then}" in out, out[-3000:]
