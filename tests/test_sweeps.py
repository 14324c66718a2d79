"""Sweeps through the real command line: the run-directory layout, re-running (nothing to do;
resuming only a killed run), one failed job not losing the others, pre-evolved from a
co-evolving sweep, refusing a directory that holds another experiment, repeating a run from
its saved config, and the joblib, submitit_local and (real local) submitit_slurm launchers."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import cli_env

from coevolve import lock, provenance, rundir, status
from coevolve.records import WALL_CLOCK_COLUMNS

pytestmark = pytest.mark.slow

GRID = ("robot=walker,cheetah", "condition=fixed,coevolving", "seed=0,1")
# smoke budget (3,000 steps), one worker, a small ES: each run takes a second or two
FAST = ("budget=smoke", "evaluation.workers=1", "es.pairs=5")
RUN_FILES = (".hydra/config.yaml", ".hydra/overrides.yaml", "provenance.json", "generations.csv",
             "variation.csv", "best.npz", "best_body.json", "final.json", "checkpoint.npz")
WALL_CLOCK = WALL_CLOCK_COLUMNS
OUTER_TIMEOUT = 180  # a hang must fail the test, not CI


def coevolve(*args: str, cwd: Path, env: dict[str, str] | None = None,
             timeout: float = OUTER_TIMEOUT) -> subprocess.CompletedProcess[str]:
    # this checkout's code, not the one the venv has installed
    env = {**(env or os.environ), "PYTHONPATH": cli_env()["PYTHONPATH"]}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-m", "coevolve", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def sweep(sweep_dir: Path, *overrides: str, **kw) -> subprocess.CompletedProcess[str]:
    return coevolve("-m", *overrides, *FAST, f"hydra.sweep.dir={sweep_dir}",
                    cwd=sweep_dir.parent, **kw)


def run_dirs(sweep_dir: Path) -> list[Path]:
    return sorted(p.parent for p in sweep_dir.glob("*/*/seed_*/provenance.json"))


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under root but Hydra's per-invocation record and the logs."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".hydra" not in p.parts and ".jobs" not in p.parts
            and p.suffix != ".log" and p.name not in ("multirun.yaml", ".lock")}


def generations(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "generations.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in WALL_CLOCK}
                for row in csv.DictReader(f)]


def prov(run_dir: Path) -> dict:
    return json.loads((run_dir / "provenance.json").read_text())


def jobs(sweep_dir: Path) -> dict[str, dict]:
    """The latest sweep command's job records, by run name."""
    out = {}
    latest = max((sweep_dir / ".jobs").iterdir())  # .jobs/<start time>-<host>-<pid>/
    for path in latest.glob("*.json"):
        record = json.loads(path.read_text())
        out[str(Path(record["run"]).relative_to(sweep_dir))] = record
    return out


def copy_sweep(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    """2 robots × 2 conditions × 2 seeds at smoke budget, with the basic launcher."""
    sweep_dir = tmp_path_factory.mktemp("smoke") / "multirun"
    proc = sweep(sweep_dir, *GRID)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (sweep_dir.parent / "stdout.txt").write_text(proc.stdout)
    return sweep_dir


# ---------------------------------------------------------------------------------- layout
def test_smoke_sweep_makes_one_directory_per_run(smoke):
    dirs = run_dirs(smoke)
    assert [str(d.relative_to(smoke)) for d in dirs] == sorted(
        f"{r}/{c}/seed_{s}" for r in ("walker", "cheetah") for c in ("fixed", "coevolving")
        for s in (0, 1))
    for d in dirs:
        robot, condition, seed = d.relative_to(smoke).parts
        for name in RUN_FILES:
            assert (d / name).is_file(), f"{d}: {name} missing"
        p = prov(d)
        assert p["status"] == "finished" and p["error"] is None
        assert (p["robot"], p["condition"], f"seed_{p['seed']}") == (robot, condition, seed)
        assert p["steps_done"] >= 3000 == p["budget_steps"]
        assert p["config"]["evaluation"]["workers"] == 1
        rows = generations(d)
        assert rows and int(rows[-1]["steps"]) == p["steps_done"]
        assert {"generation", "steps", "fitness_best", "fitness_mean", "post_eval",
                "best_post_eval"} <= set(rows[0])
        final = json.loads((d / "final.json").read_text())
        assert final["episodes"] == len(final["returns"]) == 10
        with np.load(d / "best.npz", allow_pickle=False) as best:
            genes = best["body_genes"]
        assert (condition == "fixed") == (not genes.any())
        assert json.loads((d / "best_body.json").read_text())["robot"] == robot
    assert "8 jobs: 8 ran" in (smoke.parent / "stdout.txt").read_text()
    for d in dirs:  # a run's log says where the run is
        assert f"run directory: {d.absolute()} (new run)" in (d / "coevolve.log").read_text()


def test_rerunning_a_finished_sweep_runs_nothing(smoke, tmp_path):
    sweep_dir = copy_sweep(smoke, tmp_path / "multirun")
    before = snapshot(sweep_dir)
    proc = sweep(sweep_dir, *GRID)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "8 jobs: 8 already finished (nothing to do)" in proc.stdout, proc.stdout
    assert proc.stdout.count("is already finished") == 8  # each run says so
    assert snapshot(sweep_dir) == before
    for d in run_dirs(sweep_dir):  # Hydra's record still describes the run that is there
        assert (d / ".hydra" / "overrides.yaml").read_text().count("evaluation.workers=1") == 1


def test_killed_sweep_resumes_only_the_unfinished_run(smoke, tmp_path):
    """SIGKILL a sweep in its third run; the same command skips the two finished runs, resumes
    the third (ending as if never killed) and runs the fourth."""
    sweep_dir = tmp_path / "multirun"
    grid = ("robot=walker", "condition=fixed,coevolving", "seed=0,1", "run.checkpoint_seconds=0")
    env = cli_env()
    victim = sweep_dir / "walker" / "coevolving" / "seed_0"  # the third job
    proc = subprocess.Popen([sys.executable, "-m", "coevolve", "-m", *grid, *FAST,
                             f"hydra.sweep.dir={sweep_dir}"], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (victim / "checkpoint.npz").exists():
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline, "the third run did not start"
            time.sleep(0.005)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert prov(victim)["status"] == "running" and not (victim / "final.json").exists()
    finished = [sweep_dir / "walker" / "fixed" / f"seed_{s}" for s in (0, 1)]
    before = {d: snapshot(d) for d in finished}

    again = subprocess.run([sys.executable, "-m", "coevolve", "-m", *grid, *FAST,
                            f"hydra.sweep.dir={sweep_dir}"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=OUTER_TIMEOUT)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "4 jobs: 1 ran, 1 resumed, 2 already finished" in again.stdout, again.stdout
    outcome = {name: (r["status"], r["started_as"]) for name, r in jobs(sweep_dir).items()}
    assert outcome == {"walker/fixed/seed_0": ("already finished", None),
                       "walker/fixed/seed_1": ("already finished", None),
                       "walker/coevolving/seed_0": ("finished", "resumed"),
                       "walker/coevolving/seed_1": ("finished", "new")}
    assert {d: snapshot(d) for d in finished} == before
    p = prov(victim)
    assert p["status"] == "finished" and len(p["resumes"]) == 1
    # the resumed run computed exactly what the uninterrupted one of the smoke sweep did
    reference = smoke / "walker" / "coevolving" / "seed_0"
    assert generations(victim) == generations(reference)
    assert (json.loads((victim / "final.json").read_text())
            == json.loads((reference / "final.json").read_text()))


# ----------------------------------------------------------------- pre-evolved and failures
def test_pre_evolved_from_a_sweep_and_one_failed_job(smoke, tmp_path):
    """condition.source_sweep takes each seed's co-evolving run; a seed whose source is missing
    fails alone, is named in the summary, and the sweep exits non-zero."""
    sweep_dir = copy_sweep(smoke, tmp_path / "multirun")
    shutil.rmtree(sweep_dir / "cheetah" / "coevolving" / "seed_1")
    proc = sweep(sweep_dir, "robot=walker,cheetah", "condition=pre_evolved", "seed=0,1",
                 f"condition.source_sweep={sweep_dir}")
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "4 jobs: 3 ran, 1 failed" in proc.stdout, proc.stdout
    failed = [line for line in proc.stdout.splitlines() if "FAILED" in line]
    assert len(failed) == 1 and "cheetah/pre_evolved/seed_1" in failed[0], proc.stdout
    assert "cheetah/coevolving/seed_1): no such run directory" in failed[0]
    bad = sweep_dir / "cheetah" / "pre_evolved" / "seed_1"
    assert prov(bad)["status"] == "failed" and "no such run directory" in prov(bad)["error"]
    for robot, seed in (("walker", 0), ("walker", 1), ("cheetah", 0)):
        run = sweep_dir / robot / "pre_evolved" / f"seed_{seed}"
        source = sweep_dir / robot / "coevolving" / f"seed_{seed}"
        p = prov(run)
        assert p["status"] == "finished" and (run / "final.json").is_file()
        assert p["source"]["dir"] == str(source.resolve())
        body = json.loads((run / "best_body.json").read_text())
        assert body["genes"] == json.loads((source / "best_body.json").read_text())["genes"]
        assert any(body["genes"])  # the co-evolved body, frozen
    # once the source exists, the same command runs the failed seed and only it
    shutil.copytree(smoke / "cheetah" / "coevolving" / "seed_1",
                    sweep_dir / "cheetah" / "coevolving" / "seed_1")
    again = sweep(sweep_dir, "robot=walker,cheetah", "condition=pre_evolved", "seed=0,1",
                  f"condition.source_sweep={sweep_dir}")
    assert again.returncode == 0, again.stdout + again.stderr[-3000:]
    assert "4 jobs: 1 ran, 3 already finished" in again.stdout, again.stdout
    assert prov(bad)["status"] == "finished"


# ------------------------------------------------------------ two commands on one directory
def test_a_run_another_process_holds_is_being_run_elsewhere(smoke, tmp_path):
    """A run whose lock another process holds is not run twice, nor counted as run or failed:
    the summary says who runs it, the sweep exits 3, and coevolve.status names the same holder.
    A single run exits 3 with the same line."""
    sweep_dir = copy_sweep(smoke, tmp_path / "multirun")
    shutil.rmtree(sweep_dir / "walker" / "fixed" / "seed_1")
    held = sweep_dir / "walker" / "fixed" / "seed_0"  # as if still running
    (held / "final.json").unlink()
    (held / "provenance.json").write_text(json.dumps(prov(held) | {"status": "running"}))
    with lock.holding(held):  # this process runs it, as another sweep would
        before = snapshot(held)
        holder = str(lock.holder(held))
        proc = sweep(sweep_dir, "robot=walker", "condition=fixed", "seed=0,1")
        single = coevolve("robot=walker", "condition=fixed", "seed=0", *FAST,
                          f"hydra.run.dir={held}", cwd=tmp_path)
        table = status.render(status.collect([sweep_dir]), [sweep_dir])
    assert proc.returncode == 3, proc.stdout + proc.stderr[-3000:]
    assert "sweep " in proc.stdout and "2 jobs: 1 ran, 1 being run elsewhere" in proc.stdout
    (said,) = [line for line in proc.stdout.splitlines() if "ELSEWHERE" in line]
    assert f"ELSEWHERE walker/fixed/seed_0: being run by {holder}" in said, proc.stdout
    assert jobs(sweep_dir)["walker/fixed/seed_0"]["status"] == "being run elsewhere"
    assert snapshot(held) == before  # untouched
    row = next(line for line in table.splitlines() if line.split()[:3] == ["walker", "fixed", "0"])
    assert row.split()[3] == "running" and f"run by {holder}" in row, table
    assert single.returncode == 3
    assert single.stderr.strip().endswith(f"{held} is being run by {holder}; not starting it "
                                          "twice"), single.stderr


def test_two_sweeps_on_one_directory_each_say_what_they_did(tmp_path):
    """The same sweep launched again while the first still runs: each run is done once, by one
    of them; each summary counts its own jobs (ran, already finished, or being run elsewhere by
    the other), and exits 3 exactly when it found one of its runs being run elsewhere."""
    sweep_dir = tmp_path / "multirun"
    grid = ("robot=walker", "condition=fixed", "seed=0,1,2,3", "budget.steps=6000")
    command = [sys.executable, "-m", "coevolve", "-m", *grid, *FAST[1:],
               f"hydra.sweep.dir={sweep_dir}"]
    env = cli_env()
    first = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (sweep_dir / "walker" / "fixed" / "seed_0" / "provenance.json").exists():
        assert first.poll() is None and time.monotonic() < deadline, first.communicate()
        time.sleep(0.05)
    second = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    outs = [p.communicate(timeout=OUTER_TIMEOUT * 2) for p in (first, second)]
    outcomes: dict[str, list[str]] = {}
    for proc, (out, err) in zip((first, second), outs, strict=True):
        head = next(line for line in out.splitlines() if line.startswith("sweep "))
        counts = dict(reversed(part.split(" ", 1)) for part in
                      head.split(": ", 2)[2].split(", "))
        assert sum(map(int, counts.values())) == 4, head
        assert set(counts) <= {"ran", "already finished", "being run elsewhere"}, head
        assert proc.returncode == (3 if "being run elsewhere" in counts else 0), out + err
        elsewhere = [line for line in out.splitlines() if "ELSEWHERE" in line]
        assert len(elsewhere) == int(counts.get("being run elsewhere", 0)), out
    for folder in (sweep_dir / ".jobs").iterdir():  # one folder of records per command
        for record in folder.glob("*.json"):
            r = json.loads(record.read_text())
            outcomes.setdefault(Path(r["run"]).name, []).append(r["status"])
    assert sorted(outcomes) == [f"seed_{s}" for s in range(4)], outcomes
    assert any("being run elsewhere" in o for o in outcomes.values()), outcomes
    for run in run_dirs(sweep_dir):
        said = outcomes[run.name]
        assert sorted(said) in (["being run elsewhere", "finished"],
                                ["already finished", "finished"]), (run, said)  # run once
        p = prov(run)
        assert p["status"] == "finished" and p["resumes"] == [], run  # started once, never again


def test_directory_holding_another_experiment_is_refused(smoke, tmp_path):
    sweep_dir = copy_sweep(smoke, tmp_path / "multirun")
    run = sweep_dir / "walker" / "fixed" / "seed_0"
    before = snapshot(run)
    single = coevolve("robot=walker", "condition=fixed", "seed=0", *FAST, "es.sigma=0.05",
                      f"hydra.run.dir={run}", cwd=tmp_path)
    assert single.returncode != 0
    assert "holds another experiment" in single.stderr and "es.sigma: 0.02 -> 0.05" in single.stderr
    assert snapshot(run) == before
    assert "sigma: 0.02" in (run / ".hydra" / "config.yaml").read_text()
    # in a sweep: that job fails, named with the key; the directory is untouched
    proc = sweep(sweep_dir, "robot=walker", "condition=fixed", "seed=0,1", "es.sigma=0.05")
    assert proc.returncode == 1
    assert "FAILED walker/fixed/seed_0" in proc.stdout and "es.sigma" in proc.stdout
    assert snapshot(run) == before
    assert "sigma: 0.02" in (run / ".hydra" / "config.yaml").read_text()


def test_repeat_a_run_from_its_saved_config(smoke, tmp_path):
    run = smoke / "cheetah" / "coevolving" / "seed_1"
    again = tmp_path / "again"
    proc = coevolve("--config-dir", str(run / ".hydra"), "--config-name", "config",
                    f"hydra.run.dir={again}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert prov(again)["config"] == prov(run)["config"]
    assert generations(again) == generations(run)
    # the run layer, not Hydra's defaults, writes .hydra/ and the log, as for any run
    assert (again / ".hydra" / "hydra.yaml").is_file() and (again / "coevolve.log").is_file()
    assert [p.name for p in again.glob("*.log")] == ["coevolve.log"]
    assert ((again / "final.json").read_text() == (run / "final.json").read_text())


# -------------------------------------------------------------------------------- launchers
def test_joblib_launcher(smoke, tmp_path):
    """Two runs at once; evaluation.workers defaults to the cores each may use."""
    sweep_dir = tmp_path / "multirun"
    args = ("-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "robot=walker",
            "condition=fixed,coevolving", "seed=0", "budget=smoke", "es.pairs=5",
            f"hydra.sweep.dir={sweep_dir}")
    proc = coevolve(*args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 jobs: 2 ran" in proc.stdout
    cores = len(os.sched_getaffinity(0))
    for d in run_dirs(sweep_dir):
        assert prov(d)["status"] == "finished"
        # the command typed, not the loky worker's argv; and the CPU it ran on
        assert prov(d)["command"] == [sys.executable, "-m", "coevolve", *args]
        assert prov(d)["cpu"] and prov(d)["cpu"] == provenance.cpu_model()
        assert prov(d)["config"]["evaluation"]["workers"] == max(1, cores // 2)
        reference = smoke / d.relative_to(sweep_dir)
        assert generations(d) == generations(reference)  # workers never change results


def test_a_joblib_job_starts_its_own_evaluation_workers(smoke, tmp_path):
    """A job of hydra/launcher=local runs in a loky process, whose start method its spawned
    evaluation workers once inherited and could not know: every such run failed (hung, before
    the pool could say so)."""
    sweep_dir = tmp_path / "multirun"
    proc = coevolve("-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=1", "robot=walker",
                    "condition=fixed", "seed=0", "budget=smoke", "es.pairs=5",
                    "evaluation.workers=2", f"hydra.sweep.dir={sweep_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (d,) = run_dirs(sweep_dir)
    assert generations(d) == generations(smoke / d.relative_to(sweep_dir))


def test_submitit_local_launcher(tmp_path):
    sweep_dir = tmp_path / "multirun"
    proc = coevolve("-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5",
                    "hydra.launcher.cpus_per_task=1", "robot=walker", "condition=fixed",
                    "seed=0,1", "budget=smoke", "es.pairs=5", f"hydra.sweep.dir={sweep_dir}",
                    cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 jobs: 2 ran" in proc.stdout
    for d in run_dirs(sweep_dir):
        assert prov(d)["status"] == "finished"
        assert prov(d)["config"]["evaluation"]["workers"] == 1  # from cpus_per_task


SLURM = ("hydra/launcher=slurm", "hydra.launcher.timeout_min=5",
         "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1")


@pytest.mark.slurm
def test_submitit_slurm_smoke_sweep(slurm, smoke, tmp_path):
    """Through a real (local) Slurm: one array task per run, workers from cpus_per_task."""
    sweep_dir = tmp_path / "multirun"
    proc = coevolve("-m", *SLURM, "robot=walker", "condition=fixed,coevolving", "seed=0",
                    *FAST[:1], "es.pairs=5", f"hydra.sweep.dir={sweep_dir}", cwd=tmp_path,
                    env=slurm.env())
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:] + slurm.log_tails()
    assert "2 jobs: 2 ran" in proc.stdout
    hosts = set()
    for d in run_dirs(sweep_dir):
        p = prov(d)
        assert p["status"] == "finished"
        # the node has 2 CPUs; 1 worker can only come from the job's SLURM_CPUS_PER_TASK
        assert p["config"]["evaluation"]["workers"] == 1
        assert "submitit" in " ".join(p["command"])
        hosts.add(p["host"])
        assert generations(d) == generations(smoke / d.relative_to(sweep_dir))
    assert list(sweep_dir.glob(".submitit/*/*_result.pkl"))


@pytest.mark.slurm
def test_scancelled_slurm_job_fails_the_sweep_instead_of_hanging(slurm, tmp_path):
    """Job 0 is short, job 1 runs at paper budget and is cancelled: the sweep ends (non-zero)
    within the outer timeout, names the cancelled run (scancel sends SIGTERM, so the run records
    that it was interrupted), and keeps job 0's results."""
    sweep_dir = tmp_path / "multirun"
    env = {k: v for k, v in slurm.env().items() if k != "HYDRA_FULL_ERROR"}
    env["PYTHONPATH"] = cli_env()["PYTHONPATH"]
    log = tmp_path / "sweep.log"
    cmd = [sys.executable, "-m", "coevolve", "-m", *SLURM, "robot=walker", "condition=fixed",
           "seed=0", "budget=smoke,paper", "evaluation.workers=1", "es.pairs=5",
           "hydra.sweep.subdir=${budget.name}/${robot.name}/${condition.name}/seed_${seed}",
           f"hydra.sweep.dir={sweep_dir}"]
    long_run = sweep_dir / "paper" / "walker" / "fixed" / "seed_0"
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=out,
                                stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 90
            while not (long_run / "generations.csv").exists():
                assert proc.poll() is None, log.read_text()[-3000:]
                assert time.monotonic() < deadline, log.read_text()[-3000:]
                time.sleep(0.2)
            task = next(j for j, state in slurm.jobs() if j.endswith("_1"))
            slurm.scancel(task)
            try:
                rc = proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                pytest.fail(f"sweep still running 120 s after scancel {task}:\n"
                            + log.read_text()[-3000:])
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    output = log.read_text()
    assert rc != 0, output[-3000:]
    assert "CANCELLED" in output, output[-3000:]
    assert "stopped before all its jobs reported" in output
    assert "INTERRUPTED paper/walker/fixed/seed_0" in output, output[-3000:]
    assert prov(long_run)["status"] == "interrupted"  # resumable by the same command
    short = sweep_dir / "smoke" / "walker" / "fixed" / "seed_0"
    assert prov(short)["status"] == "finished" and (short / "final.json").is_file()


# the run the requeue test sends to Slurm, less its budget: sized on the machine at hand
REQUEUED_RUN = ("robot=walker", "condition=fixed", "seed=0", "es.pairs=5", "evaluation.workers=1")
# seconds of computing the requeued run needs: with USR2 25 s before the one-minute limit (Slurm
# sends it up to 30 s earlier still), a submission computes for 5 to 35 s, so a minute's run
# needs two submissions or more, and ends well within the test's 900 s
REQUEUED_RUN_S = 60.0


def _requeued_run_budget(tmp_path: Path) -> str:
    """The budget override that makes REQUEUED_RUN last REQUEUED_RUN_S here: a fixed step count
    finished within one submission on a fast machine (CI at cad08ad: 100,000 steps, no requeue),
    so the test measures this machine's steps/s on a short run of the same config first."""
    probe = tmp_path / "probe"
    proc = coevolve(*REQUEUED_RUN, "budget.steps=20000", f"hydra.run.dir={probe}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    last = rundir.read_generations(probe).iloc[-1]
    steps_per_s = last["steps"] / last["wall_time"]
    return f"budget.steps={round(steps_per_s * REQUEUED_RUN_S, -3):.0f}"


# how long a requeued job stays held before the test lets it start: released at once, Slurm
# may start it while its last attempt is still being torn down, and kills it ("Killing
# non-startable batch JobId=...: Job credential revoked"), a real failure no cluster sees
REQUEUE_HOLD_S = 5.0


def _release_requeued(slurm, held_since: dict[str, float]) -> None:
    """Let a requeued job start again soon: Slurm holds a requeued job back for two minutes
    (its BeginTime), which would only make this test long; the requeue itself is Slurm's and
    submitit's, as on any cluster. `held_since`: when each held job was first seen held."""
    out = slurm.run("squeue", "-h", "-o", "%i %T %r", check=False).stdout
    for job_id, state, reason in (line.split(None, 2) for line in out.splitlines() if line):
        if state == "PENDING" and reason.strip() == "BeginTime":
            since = held_since.setdefault(job_id, time.monotonic())
            if time.monotonic() - since >= REQUEUE_HOLD_S:
                slurm.run("scontrol", "update", f"JobId={job_id}", "StartTime=now", check=False)
                del held_since[job_id]


def _sweep_through_requeues(slurm, sweep_dir: Path, env: dict[str, str], log: Path,
                            budget: str) -> tuple[int, list[str]]:
    """The one-job Slurm sweep of REQUEUED_RUN under a one-minute limit, watched to its end:
    its exit code, and what coevolve.status said of the run (each change once)."""
    run = sweep_dir / "walker" / "fixed" / "seed_0"
    states: list[str] = []
    with log.open("w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "coevolve", "-m", "hydra/launcher=slurm",
                                 "hydra.launcher.timeout_min=1",
                                 "hydra.launcher.signal_delay_s=25",
                                 "hydra.launcher.max_num_timeout=30",
                                 "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1",
                                 *REQUEUED_RUN, budget, f"hydra.sweep.dir={sweep_dir}"],
                                cwd=sweep_dir.parent, env=env, stdout=out,
                                stderr=subprocess.STDOUT)
        held_since: dict[str, float] = {}
        try:
            deadline = time.monotonic() + 900
            while proc.poll() is None:
                assert time.monotonic() < deadline, log.read_text()[-3000:]
                _release_requeued(slurm, held_since)
                if run.is_dir():  # what coevolve.status says of the run (its table's row)
                    now = status.read_run(run, lock.held(), 900, time.time()).state
                    if not states or states[-1] != now:
                        states.append(now)
                time.sleep(0.5)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return proc.returncode, states


@pytest.mark.slurm
def test_a_slurm_job_at_its_time_limit_is_requeued_and_ends_as_an_uninterrupted_run(
        slurm, tmp_path):
    """A run needing a few minutes under Slurm's one-minute limit: before each time limit
    Slurm sends USR2 (signal_delay_s), submitit requeues the job, the run records it requeued
    and stops; the requeued job resumes it from its checkpoint. It ends with the rows of an
    uninterrupted run; coevolve.status shows it requeued, then running, then finished; the
    summary counts the requeues. With several requeues, submitit's own driver would read one
    of them as FAILED, often, and give up on the job (coevolve/slurm.py): one sweep, no retry."""
    reference = tmp_path / "reference"
    env = {**slurm.env(), "PYTHONPATH": cli_env()["PYTHONPATH"]}
    env.pop("HYDRA_FULL_ERROR", None)
    budget = _requeued_run_budget(tmp_path)
    alone = subprocess.Popen([sys.executable, "-m", "coevolve", *REQUEUED_RUN, budget,
                              f"hydra.run.dir={reference}"], cwd=tmp_path, env=cli_env(),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sweep_dir, log = tmp_path / "multirun", tmp_path / "sweep.log"
    try:
        rc, states = _sweep_through_requeues(slurm, sweep_dir, env, log, budget)
    finally:
        alone.wait(timeout=600)
    run = sweep_dir / "walker" / "fixed" / "seed_0"
    output = log.read_text()
    assert rc == 0, output[-3000:] + slurm.log_tails()
    assert alone.returncode == 0, alone.stderr.read()[-3000:]
    states.append(status.collect([sweep_dir])[0].state)
    p = prov(run)
    stops = p.get("interruptions", [])
    assert stops, f"the run finished within one submission ({budget}): too short for this machine"
    assert all(s["signal"] == "SIGUSR2" and s["requeued"] for s in stops), stops
    assert p["status"] == "finished" and len(p["resumes"]) == len(stops)
    requeues = jobs(sweep_dir)["walker/fixed/seed_0"]["requeues"]
    assert requeues >= len(stops)  # a USR2 before the run began requeued a job that had no run
    # requeued, then running again, then finished: in that order
    order = iter(states)
    assert all(state in order for state in ("requeued", "running", "finished")), states
    assert jobs(sweep_dir)["walker/fixed/seed_0"]["status"] == "finished"
    times = f"{requeues} time{'s' if requeues > 1 else ''}"
    assert f"1 jobs: 1 resumed; requeued {times} in all" in output, output[-3000:]
    assert f"REQUEUED walker/fixed/seed_0: {requeues} time(s)" in output
    assert generations(run) == generations(reference)
    assert (run / "final.json").read_text() == (reference / "final.json").read_text()
    for job_log in sweep_dir.glob(".submitit/*/*_log.*"):
        assert "Traceback" not in job_log.read_text(), job_log


def test_a_sweep_stopped_early_still_prints_what_it_knows(smoke, tmp_path):
    """A sweep that dies before its end (a cancelled Slurm job, Ctrl-C) prints the partial summary
    on the way out, even when nothing had imported pandas yet (it cannot be imported at exit)."""
    sweep_dir = copy_sweep(smoke, tmp_path / "multirun")
    code = ("import sys; from omegaconf import OmegaConf; from coevolve.sweep import SweepSummary\n"
            "assert 'pandas' not in sys.modules, 'the test needs pandas not imported yet'\n"
            "SweepSummary().on_multirun_start(OmegaConf.create("
            f"{{'hydra': {{'sweep': {{'dir': {str(sweep_dir)!r}}}}}}}))\n"
            "sys.exit(2)")
    env = {**os.environ, "PYTHONPATH": cli_env()["PYTHONPATH"]}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "stopped before all its jobs reported" in proc.stderr, proc.stderr
    assert "runs under" in proc.stderr and "8 runs" in proc.stderr, proc.stderr
