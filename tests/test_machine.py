"""A hostile machine (issue 19): a worker process that cannot start, a /dev/shm that is full or
missing, and what the user sees while it all works (no pybullet banner). Each ends in one line
naming what is wrong, or in a run identical to one on a kind machine."""

from __future__ import annotations

import _multiprocessing
import ast
import contextlib
import dataclasses
import errno
import json
import logging
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from helpers import ROOT, SMALL, cli_env, run_inprocess

from coevolve import robots
from coevolve.body import Walker
from coevolve.evolution.evaluation import EpisodeTask, Evaluator, EvaluatorSpec
from coevolve.robots import WALKER, Robot
from coevolve.runner import RunError
from coevolve.world import WorldSettings, scratch

RUN = ["robot=walker", "condition=coevolving", "seed=2", "budget.steps=1500", *SMALL]


class Ghost(Walker):
    robot = "ghost"


# a robot registered in this process only: the run knows it, its spawned workers do not
GHOST = Robot("ghost", Ghost, dataclasses.replace(WALKER.task, robot="ghost"), "Ghost")


def _task(n_obs: int = 22, n_genes: int = 0) -> EpisodeTask:
    return EpisodeTask(np.zeros(1456), np.zeros(n_genes), np.zeros(n_obs), np.ones(n_obs),
                       np.random.SeedSequence(0), np.random.SeedSequence([0, 1]))


@contextlib.contextmanager
def _deadline(seconds: int) -> Iterator[None]:
    """Fail, rather than hang, when the body does not end within `seconds`."""
    def hung(signum: int, frame: object) -> None:
        raise TimeoutError(f"still going after {seconds} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


# ----------------------------------------------------------------- 1. a worker that cannot start
def test_a_worker_that_cannot_start_fails_the_run_at_once_and_is_recorded(tmp_path, monkeypatch):
    """multiprocessing.Pool started a new worker for each one whose start failed, forever (530
    of them in one run): the run hung at `running`. Now it fails at once, naming the worker's
    error in one line, and is recorded failed."""
    monkeypatch.setattr(robots.ROBOTS, "_things", {**robots.ROBOTS._load(), "ghost": GHOST})
    monkeypatch.setitem(robots.ROBOTS._origins, "ghost", "this test")
    run_dir = tmp_path / "run"
    with _deadline(60), pytest.raises(RunError) as err:
        run_inprocess(run_dir, ["robot=walker", "robot.name=ghost", "condition=fixed",
                                "budget.steps=2000", "es.pairs=2", "evaluation.workers=2"])
    said = "a worker process could not start: PluginError: unknown robot 'ghost'"
    assert str(err.value).startswith(said) and "\n" not in str(err.value), err.value
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["status"] == "failed" and said in prov["error"]


# ------------------------------------------------------------------------------- 2. /dev/shm
@pytest.fixture
def fresh_scratch(monkeypatch):
    """This process as if it had never left /dev/shm (the fallback is said once per process)."""
    monkeypatch.setattr(scratch, "_on_disk", False)


def _fallbacks(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "body files go to" in r.getMessage()]


def _full(monkeypatch) -> None:
    """/dev/shm refuses every file, as a full one does."""
    write = scratch._write

    def full(path: str, text: str) -> None:
        if path.startswith(scratch.SHM):
            raise OSError(errno.ENOSPC, "No space left on device", path)
        write(path, text)

    monkeypatch.setattr(scratch, "_write", full)


def _missing(monkeypatch) -> None:
    monkeypatch.setattr(scratch, "SHM", str(Path(scratch.tempfile.gettempdir()) / "no-shm"))


@pytest.mark.parametrize(("machine", "why"), [
    (_missing, "no-shm is missing or not writable"),
    (_full, "cannot take the body file (No space left on device)")])
def test_body_files_fall_back_to_the_temporary_directory_said_once(
        machine, why, monkeypatch, fresh_scratch, caplog):
    spec = EvaluatorSpec("walker", "tanh", WorldSettings(max_steps=30), 50, 0.01)
    kind = Evaluator(spec)
    expected = [kind(_task(n_genes=14)).ret for _ in range(2)]
    kind.close()
    machine(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="coevolve"):
        evaluators = [Evaluator(spec), Evaluator(spec)]
        got = [e(_task(n_genes=14)).ret for e in evaluators]
    assert got == expected  # the same episodes, from the other directory
    said = _fallbacks(caplog)
    assert len(said) == 1 and why in said[0], said
    for e in evaluators:
        e.close()
    left = Path(scratch.tempfile.gettempdir()).glob(f"coevolve-body-{os.getpid()}-*")
    assert not list(left), "a body file outlived its load"


def test_a_full_dev_shm_costs_speed_not_the_run(tmp_path, monkeypatch, fresh_scratch, caplog):
    """With one worker the body file write failed with Errno 28 and a Hydra traceback."""
    _full(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="coevolve"):
        run_inprocess(tmp_path / "run", [*RUN[:3], "budget.steps=1", *SMALL])  # a generation
    assert _fallbacks(caplog) == [
        f"{scratch.SHM} cannot take the body file (No space left on device); body files go to "
        f"{scratch.tempfile.gettempdir()} instead (a little slower)"]
    assert json.loads((tmp_path / "run" / "provenance.json").read_text())["status"] == "finished"


def test_no_room_for_multiprocessing_s_semaphores_is_one_line(tmp_path, monkeypatch):
    """With two workers multiprocessing could not make its semaphores: a traceback."""
    class NoRoom:  # what sem_open says when /dev/shm is full
        SEM_VALUE_MAX = _multiprocessing.SemLock.SEM_VALUE_MAX

        def __init__(self, *args, **kwargs) -> None:
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(_multiprocessing, "SemLock", NoRoom)
    with pytest.raises(RunError) as err:
        run_inprocess(tmp_path / "run", [*RUN, "evaluation.workers=2"])
    message = str(err.value)
    assert "\n" not in message
    assert "cannot start 2 worker processes" in message and "/dev/shm" in message
    assert "evaluation.workers=1" in message
    prov = json.loads((tmp_path / "run" / "provenance.json").read_text())
    assert prov["status"] == "failed" and "semaphores" in prov["error"]


# --------------------------------------------------------------------- 8. what the user sees
def test_no_pybullet_banner_in_any_process():
    """pybullet printed its build time in every process that imported it: twice per command
    (it re-executes itself under pinned numerics), and once in each worker. All of coevolve
    imports it through coevolve.world.physics, which keeps it quiet (a process importing every
    part that steps the world prints nothing)."""
    direct = []
    for top in ("coevolve", "analysis", "bench"):
        for path in (ROOT / top).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import | ast.ImportFrom):
                    names = [a.name for a in node.names] if isinstance(node, ast.Import) \
                        else [node.module or ""]
                    if "pybullet" in names:
                        direct.append(str(path.relative_to(ROOT)))
    assert direct == ["coevolve/world/physics.py"]
    code = "import coevolve.evolution.evaluation, coevolve.render, coevolve.world.compiled"
    proc = subprocess.run([sys.executable, "-c", code], env=cli_env(), cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "pybullet build time" not in proc.stderr + proc.stdout
