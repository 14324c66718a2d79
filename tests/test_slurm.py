"""The Slurm sweep's driver does not give up on a job Slurm is requeueing (coevolve/slurm.py),
against stand-in `sacct` and `squeue` commands: sacct says how the attempt ended, squeue whether
slurmctld still holds the job."""

from __future__ import annotations

import os
import stat

import pytest
from submitit.slurm.slurm import SlurmJob

from coevolve import slurm


@pytest.fixture
def cluster(tmp_path, monkeypatch):
    """set(sacct_state, squeue_output, squeue_rc): what the stand-in commands answer next."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()

    def command(name: str, body: str) -> None:
        path = bin_dir / name
        path.write_text(f"#!/bin/sh\n{body}\n")
        path.chmod(path.stat().st_mode | stat.S_IXUSR)

    def answer(sacct_state: str, squeue_output: str = "", squeue_rc: int = 0) -> None:
        command("sacct", f"echo 'JobID|State|NodeList'; echo '42_0|{sacct_state}|node1'")
        command("squeue", f"echo '{squeue_output}'; echo \"$@\" >> {tmp_path}/squeue.calls; "
                          f"exit {squeue_rc}")

    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    answer.calls = tmp_path / "squeue.calls"  # type: ignore[attr-defined]
    return answer


def _watcher() -> slurm.RequeueAwareWatcher:
    watcher = slurm.RequeueAwareWatcher(delay_s=600)
    watcher.register_job("42_0")
    return watcher


def test_a_job_sacct_reads_failed_while_squeue_holds_it_is_not_done(cluster, caplog):
    """The race of docs/slurm.md: the attempt a requeue ended shows FAILED in sacct while
    slurmctld already holds the job PENDING again; submitit alone would give up on it."""
    cluster("FAILED", "PENDING")
    watcher = _watcher()
    with caplog.at_level("INFO", logger="coevolve.slurm"):
        assert not watcher.is_done("42_0", mode="force")
        assert not watcher.is_done("42_0", mode="force")
    assert caplog.messages == [
        "job 42_0: sacct says FAILED, but Slurm holds it PENDING (requeued): waiting for it"]
    watcher.update()  # the shared update must not file it among the finished either
    assert "42_0" not in watcher._finished
    assert "--jobs 42_0" in cluster.calls.read_text()
    # the requeued job runs, then ends: done once squeue no longer holds it
    cluster("FAILED", "", squeue_rc=1)  # squeue: "Invalid job id specified"
    assert watcher.is_done("42_0", mode="force")
    watcher.update()
    assert "42_0" in watcher._finished


@pytest.mark.parametrize("queued", ["FAILED", "CANCELLED", "TIMEOUT"])
def test_a_job_that_ended_unfinished_is_done(cluster, queued):
    """squeue still lists a job that ended a moment ago, in its final state: nothing to wait
    for, so the sweep reports the failure as submitit would."""
    cluster("FAILED", queued)
    assert _watcher().is_done("42_0", mode="force")


def test_completed_and_running_jobs_are_read_from_sacct_alone(cluster):
    cluster("COMPLETED", "PENDING")
    assert _watcher().is_done("42_0", mode="force")
    cluster("RUNNING", "RUNNING")
    assert not _watcher().is_done("42_0", mode="force")
    assert not cluster.calls.exists()  # squeue is asked only about jobs sacct says ended


def test_without_an_answer_from_squeue_sacct_is_believed(cluster, monkeypatch, tmp_path):
    """A sweep must never wait forever on a job nobody can see."""
    cluster("FAILED", "", squeue_rc=1)
    assert _watcher().is_done("42_0", mode="force")
    monkeypatch.setenv("PATH", str(tmp_path / "no-such-dir"))  # no squeue at all
    assert slurm.queued_state("42_0") is None


def test_the_watcher_is_the_slurm_jobs_only_while_a_sweep_launches():
    before = SlurmJob.watcher
    with slurm.requeue_aware():
        assert isinstance(SlurmJob.watcher, slurm.RequeueAwareWatcher)
        assert SlurmJob.watcher._delay_s == before._delay_s
    assert SlurmJob.watcher is before


def test_the_slurm_launcher_is_one_hydra_can_instantiate():
    """Hydra instantiates only the launchers it discovers in the hydra_plugins namespace (the
    presets' values: tests/test_config.py)."""
    from hydra.core.plugins import Plugins
    from hydra.plugins.launcher import Launcher
    from test_config import composed

    target = composed("hydra/launcher=slurm", hydra=True).hydra.launcher._target_
    found = {f"{c.__module__}.{c.__name__}" for c in Plugins.instance().discover(Launcher)}
    assert target == "hydra_plugins.coevolve_slurm.RequeueAwareSlurmLauncher" and target in found
