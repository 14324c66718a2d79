"""The run directory's edges (issue 9), found by breaking things on purpose: a damaged checkpoint
or record, a read-only directory, a sweep job that cannot write its directory, a refused
directory left exactly as it was, and a full disk. Each case ends in one line naming the file and
the way out, or in a resumed run identical to an uninterrupted one; never in lost results.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import (
    SMALL,
    assert_same_results,
    cli_env,
    generations,
    kill_group,
    load_json,
    output,
    run_cli,
    run_inprocess,
    start_cli,
    wait_for_rows,
)

from coevolve import render
from coevolve.evolution.engine import Evolution
from coevolve.records import GENERATION_COLUMNS, RunRecorder
from coevolve.runner import RunError

# the contract's names, spelled out: these tests also ran against the code before issue 9
CHECKPOINT, PROVENANCE, GENERATIONS = "checkpoint.npz", "provenance.json", "generations.csv"
BEST, FINAL = "best.npz", "final.json"

# ~9 generations of a small walker; a checkpoint every generation
RUN = ["robot=walker", "condition=fixed", "seed=1", "budget.steps=3000", *SMALL,
       "run.checkpoint_seconds=0"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The run, never interrupted."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    done = run_cli(run_dir, RUN)
    assert done.returncode == 0, output(done)[-3000:]
    return run_dir


def killed(run_dir: Path, rows: int = 4) -> Path:
    """The run SIGKILLed once `rows` generations are on disk (checkpointed each generation),
    with a checkpoint.npz (a kill between the two renames of a checkpoint write leaves only the
    previous one: then resumed and killed again)."""
    for attempt in range(3):
        proc = start_cli(run_dir, RUN)
        wait_for_rows(proc, run_dir, rows + attempt)
        kill_group(proc)
        if (run_dir / CHECKPOINT).exists():
            break
    assert not (run_dir / FINAL).exists()
    return run_dir


def one_error_line(text: str) -> str:
    """The error a user sees: no traceback, and its message on one line (Hydra's own lines and
    log records aside; pybullet's build banner is silenced, so it would count)."""
    assert "Traceback" not in text, text[-3000:]
    lines = [line for line in text.splitlines()
             if line and not line.startswith(("Set the environment", "Error executing job",
                                                "["))]
    assert len(lines) == 1, lines
    return lines[0]


# ------------------------------------------------------------------ 1. damaged files
@pytest.fixture(scope="module")
def stopped(tmp_path_factory) -> Path:
    """A run killed part way, to be copied by the tests that damage one of its files."""
    return killed(tmp_path_factory.mktemp("stopped") / "run")


def copy(run_dir: Path, to: Path) -> Path:
    shutil.copytree(run_dir, to, symlinks=True)
    return to


@pytest.mark.slow
def test_a_damaged_checkpoint_falls_back_to_the_previous_one_and_ends_identical(
        reference, stopped, tmp_path):
    run_dir = copy(stopped, tmp_path / "run")
    with open(run_dir / CHECKPOINT, "r+b") as f:  # truncated, as by a bad copy
        f.truncate(20_000)
    done = run_cli(run_dir, RUN)
    assert done.returncode == 0, output(done)[-3000:]
    assert "checkpoint.npz is damaged" in output(done)
    assert "resuming from checkpoint.previous.npz" in output(done)
    assert_same_results(run_dir, reference)


@pytest.mark.slow
def test_no_good_checkpoint_is_one_message_naming_the_way_out(stopped, tmp_path):
    run_dir = copy(stopped, tmp_path / "run")
    rows = (run_dir / GENERATIONS).read_text()
    for path in run_dir.glob("checkpoint*.npz"):
        path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(RunError) as err:  # a RunError prints as its message alone (case 2)
        run_inprocess(run_dir, RUN)
    line = str(err.value)
    assert "\n" not in line
    assert "no checkpoint to resume from: checkpoint.npz is damaged" in line
    assert "delete checkpoint.npz and checkpoint.previous.npz" in line
    assert (run_dir / GENERATIONS).read_text() == rows  # nothing lost meanwhile


def test_a_damaged_provenance_json_is_refused_not_taken_for_a_new_run(stopped, tmp_path):
    run_dir = copy(stopped, tmp_path / "run")
    (run_dir / PROVENANCE).write_text('{"status": "running", "rob')
    with pytest.raises(RunError) as err:
        run_inprocess(run_dir, RUN)
    message = str(err.value)
    assert "provenance.json: not valid JSON" in message and "\n" not in message
    assert "restore it from a copy" in message
    assert (run_dir / PROVENANCE).read_text() == '{"status": "running", "rob'


def test_a_damaged_row_before_the_checkpoint_is_refused_not_dropped(stopped, tmp_path):
    run_dir = copy(stopped, tmp_path / "run")
    path = run_dir / GENERATIONS
    lines = path.read_text().split("\n")
    lines[2] = lines[2][:40]  # generation 2 cut short
    path.write_text("\n".join(lines))
    with pytest.raises(RunError) as err:
        run_inprocess(run_dir, RUN)
    assert "generations.csv: line 3 has" in str(err.value)
    assert path.read_text() == "\n".join(lines)


def test_a_damaged_best_npz_is_one_line_for_render(reference, tmp_path, capsys):
    run_dir = copy(reference, tmp_path / "run")
    (run_dir / BEST).write_bytes((run_dir / BEST).read_bytes()[:500])
    assert render.main([str(run_dir), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"render: {run_dir / BEST}: damaged (") and "\n" not in err


# ------------------------------------------------------------- 2. read-only directories
@contextlib.contextmanager
def immutable(*paths: Path) -> Iterator[None]:
    """chattr +i on `paths` (root, on a filesystem with the flag), undone at the end."""
    if os.geteuid() != 0 or shutil.which("chattr") is None:
        pytest.skip("needs root and chattr to make a directory immutable")
    done = subprocess.run(["chattr", "-R", "+i", *map(str, paths)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"chattr +i is not supported here: {done.stderr.decode().strip()}")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-R", "-i", *map(str, paths)], check=True)


def test_a_read_only_run_directory_is_one_message_naming_it(stopped, tmp_path):
    run_dir = copy(stopped, tmp_path / "run")
    with immutable(run_dir):
        done = run_cli(run_dir, RUN)
    assert done.returncode == 1
    line = one_error_line(done.stderr)
    assert line.startswith(f"{run_dir}: cannot be written") and "chattr -i" in line
    # and a new run under a directory that cannot be written is refused before Hydra makes it
    parent = tmp_path / "locked"
    parent.mkdir()
    with immutable(parent):
        done = run_cli(parent / "run", RUN)
    assert done.returncode == 1
    line = one_error_line(done.stderr)
    assert line.startswith(f"coevolve: {parent / 'run'}: cannot be written ({parent})")


# ---------------------------------------------------- 3. a job that cannot write its directory
@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["basic", "local"])
def test_a_job_that_cannot_write_its_directory_fails_alone(launcher, tmp_path):
    sweep_dir = tmp_path / "multirun"
    blocked = sweep_dir / "walker" / "fixed" / "seed_1"  # the first job: the next still run
    blocked.mkdir(parents=True)
    choose = ["hydra/launcher=local", "hydra.launcher.n_jobs=2"] if launcher == "local" else []
    with immutable(blocked):
        done = subprocess.run(
            [sys.executable, "-m", "coevolve", "-m", *choose, "robot=walker", "condition=fixed",
             "seed=1,2", "budget.steps=500", *SMALL, "evaluation.workers=1",
             f"hydra.sweep.dir={sweep_dir}"],
            cwd=tmp_path, env=cli_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, output(done)[-3000:]
    assert "Traceback" not in output(done)
    assert "2 jobs: 1 ran, 1 failed" in done.stdout
    assert f"FAILED walker/fixed/seed_1: RunError: {blocked}: cannot be written" in done.stdout
    assert load_json(blocked.parent / "seed_2" / PROVENANCE)["status"] == "finished"


@pytest.mark.parametrize("launcher", ["basic", "local"])
def test_a_sweep_with_a_locked_parent_is_refused_before_any_job(launcher, tmp_path):
    """Hydra's launchers make a job's directory before coevolve's code runs: a job whose
    directory would go inside a locked one used to stop the sweep part-way with a traceback."""
    sweep_dir = tmp_path / "multirun"
    locked = sweep_dir / "walker" / "fixed"
    locked.mkdir(parents=True)
    choose = ["hydra/launcher=local"] if launcher == "local" else []
    with immutable(locked):
        done = subprocess.run(
            [sys.executable, "-m", "coevolve", "-m", *choose, "robot=walker",
             "condition=coevolving,fixed", "seed=1,2", "budget.steps=500", *SMALL,
             f"hydra.sweep.dir={sweep_dir}"],
            cwd=tmp_path, env=cli_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, output(done)[-3000:]
    line = one_error_line(done.stderr)
    assert line.startswith(f"coevolve: {locked / 'seed_1'}: cannot be written ({locked})")
    assert line.endswith("2 of the sweep's 4 jobs would make their run directory there, so no "
                         "job was started")
    assert sorted(sweep_dir.rglob("*")) == [sweep_dir / "walker", locked]  # co-evolving too
    # run directories already there (a finished study locked against change) are not refused:
    # each job is left to the run layer, which says what it can of its own directory
    for seed in (1, 2):
        (locked / f"seed_{seed}").mkdir()
    with immutable(locked):
        done = subprocess.run(
            [sys.executable, "-m", "coevolve", "-m", *choose, "robot=walker", "condition=fixed",
             "seed=1,2", "budget.steps=500", *SMALL, f"hydra.sweep.dir={sweep_dir}"],
            cwd=tmp_path, env=cli_env(), capture_output=True, text=True, timeout=300)
    assert "2 jobs: 2 failed" in done.stdout, output(done)[-3000:]
    assert f"FAILED walker/fixed/seed_2: RunError: {locked / 'seed_2'}: cannot be" in done.stdout
    # jobs placed by what only the launcher knows (the job number) are not checked, and the
    # sweep runs as Hydra would run it
    with immutable(locked):
        done = subprocess.run(
            [sys.executable, "-m", "coevolve", "-m", *choose, "robot=walker", "condition=fixed",
             "seed=1,2", "budget.steps=300", *SMALL, f"hydra.sweep.dir={sweep_dir}",
             "hydra.sweep.subdir=job_${hydra.job.num}"],
            cwd=tmp_path, env=cli_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "2 jobs: 2 ran" in done.stdout, output(done)[-3000:]
    assert "Callback SweepSummary.on_multirun_start raised" not in done.stderr


# ------------------------------------------------------------- 4. a refused directory
def snapshot(root: Path) -> dict[str, tuple[int, bytes | None]]:
    """Every file and directory under root (root too): modification time and bytes."""
    return {str(p.relative_to(root)): (p.stat().st_mtime_ns,
                                       p.read_bytes() if p.is_file() else None)
            for p in [root, *sorted(root.rglob("*"))]}


def test_a_refused_or_finished_directory_is_untouched_byte_for_byte(reference, tmp_path):
    run_dir = copy(reference, tmp_path / "run")
    before = snapshot(run_dir)
    done = run_cli(run_dir, [*RUN, "es.sigma=0.05"])
    assert done.returncode == 1
    assert "holds another experiment; not touching it" in one_error_line(done.stderr)
    assert snapshot(run_dir) == before
    done = run_cli(run_dir, RUN)  # finished: nothing to do, nothing written
    assert done.returncode == 0 and "already finished" in done.stdout
    assert snapshot(run_dir) == before


# ---------------------------------------------------------------------------- disk full
@pytest.fixture
def small_disk(tmp_path) -> Iterator[Path]:
    """A 4 MB ext4 of its own with 1 KiB blocks, on a loop device (as root), so the test can fill
    it for real and a generations.csv row soon needs a new block. No delayed allocation and no
    group preallocation: a full disk then has no block set aside for a growing file."""
    if os.geteuid() != 0 or shutil.which("mkfs.ext4") is None:
        pytest.skip("needs root and mkfs.ext4 to mount a small filesystem")
    image, mount = tmp_path / "disk.img", tmp_path / "disk"
    mount.mkdir()
    with open(image, "wb") as f:
        f.truncate(4 << 20)
    for command in (["mkfs.ext4", "-q", "-b", "1024", "-m", "0", "-O", "^has_journal",
                     str(image)], ["mount", "-o", "loop,nodelalloc", str(image), str(mount)]):
        done = subprocess.run(command, capture_output=True)
        if done.returncode != 0:
            pytest.skip(f"cannot make a small filesystem: {done.stderr.decode().strip()}")
    try:
        device = next(line.split()[0] for line in Path("/proc/mounts").read_text().splitlines()
                      if line.split()[1] == str(mount))
        with contextlib.suppress(OSError):  # every file its own allocation stream
            Path(f"/sys/fs/ext4/{Path(device).name}/mb_stream_req").write_text("0")
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def fill(disk: Path) -> Path:
    """Write zeros until the filesystem says ENOSPC, sync, and again until nothing more fits
    after a sync (delayed allocation frees what it had reserved once it writes the blocks); the
    file that holds them."""
    filler = disk / "filler"
    with open(filler, "ab", buffering=0) as f:
        while True:
            written = 0
            for chunk in (1 << 16, 1 << 12, 1 << 8, 1):
                with contextlib.suppress(OSError):
                    while True:
                        written += f.write(b"\0" * chunk)
            os.sync()
            if not written:
                return filler


def fills_before(monkeypatch, owner, name: str, disk: Path, when) -> dict[str, bytes]:
    """Make `owner.name` fill the disk just before the call for which `when(*args)` is true
    (`after`: just after it returns); returns what the checkpoint held then."""
    real = getattr(owner, name)
    seen: dict[str, bytes] = {}

    def wrapped(*args, **kwargs):
        if not seen and when(*args):
            checkpoint = disk / "run" / CHECKPOINT
            seen["checkpoint"] = checkpoint.read_bytes() if checkpoint.exists() else b""
            fill(disk)
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)
    return seen


def fills_after(monkeypatch, owner, name: str, disk: Path) -> dict[str, bytes]:
    """Make `owner.name` fill the disk as it returns (the write after it hits ENOSPC)."""
    real = getattr(owner, name)
    seen: dict[str, bytes] = {}

    def wrapped(*args, **kwargs):
        out = real(*args, **kwargs)
        seen["checkpoint"] = (disk / "run" / CHECKPOINT).read_bytes()
        fill(disk)
        return out

    monkeypatch.setattr(owner, name, wrapped)
    return seen


def crosses_a_block(recorder: RunRecorder, row: dict) -> bool:
    """This generations.csv row (past the first) needs a new block of the filesystem."""
    path = recorder.dir / GENERATIONS
    size, block = path.stat().st_size, os.statvfs(path).f_bsize
    line = ",".join(repr(float(row[c])) if isinstance(row[c], float) else str(row[c])
                    for c in GENERATION_COLUMNS)
    return row["generation"] > 1 and size % block + len(line) + 1 > block


def _third(*args) -> bool:
    _third.calls += 1  # type: ignore[attr-defined]
    return _third.calls == 3  # type: ignore[attr-defined]


@pytest.mark.slow
@pytest.mark.parametrize("site", ["checkpoint", "csv row", "provenance.json"])
def test_disk_full_is_one_error_and_the_same_command_resumes_identically(
        site, small_disk, reference, monkeypatch):
    run_dir = small_disk / "run"
    _third.calls = 0  # type: ignore[attr-defined]
    with monkeypatch.context() as patch:
        seen = {"checkpoint": lambda: fills_before(patch, Evolution, "_write", small_disk,
                                                   _third),
                "csv row": lambda: fills_before(patch, RunRecorder, "generation", small_disk,
                                                crosses_a_block),
                # the run is done: the next write is provenance.json saying so
                "provenance.json": lambda: fills_after(patch, Evolution, "run", small_disk),
                }[site]()
        with pytest.raises(RunError) as err:
            run_inprocess(run_dir, RUN)
    message = str(err.value)
    assert "\n" not in message and os.strerror(errno.ENOSPC) in message
    assert {"checkpoint": CHECKPOINT, "csv row": GENERATIONS,
            "provenance.json": PROVENANCE}[site] in message
    assert "run the same command again" in message
    assert (run_dir / CHECKPOINT).read_bytes() == seen["checkpoint"]  # the last good one
    (small_disk / "filler").unlink()
    run_inprocess(run_dir, RUN)
    assert load_json(run_dir / PROVENANCE)["status"] == "finished"
    assert_same_results(run_dir, reference)
    assert len(generations(run_dir)) == len(generations(reference))
