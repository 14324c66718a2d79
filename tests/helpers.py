"""Shared helpers of the evolution and resume tests: compose a config, run it in this process or
through the real command line, and compare two run directories file by file."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from coevolve.config import CONFIG_DIR
from coevolve.records import WALL_CLOCK_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
WALL_CLOCK = WALL_CLOCK_COLUMNS

# small ES for fast tests: 2·5 candidates + centroid + 3 post-evaluation episodes per generation
SMALL = ("es.pairs=5",)
# chains never terminate early (1000-step episodes): shorter episodes keep their runs short
SHORT_CHAIN = ("world.max_steps=50", "es.pairs=3")


def quick_overrides(robot: str) -> tuple[str, ...]:
    return SHORT_CHAIN if robot.startswith("chain") else SMALL


# ------------------------------------------------------------------------------ in-process
def compose(overrides: Iterable[str]):
    """The config `python -m coevolve <overrides>` would run (Hydra's compose API)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from coevolve.config import register

    register()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=list(overrides))


def run_inprocess(run_dir: Path, overrides: Iterable[str]) -> dict[str, Any]:
    """coevolve.runner.run on a composed config, in this process."""
    from coevolve import config
    from coevolve.runner import run

    overrides = list(overrides)
    if not any(o.startswith("evaluation.workers=") for o in overrides):
        overrides.append("evaluation.workers=1")
    cfg = compose(overrides)
    typed = getattr(config, "typed", None)  # what `python -m coevolve` hands the runner
    return run(typed(cfg) if typed else cfg, Path(run_dir), overrides)


# ------------------------------------------------------------------------------ command line
def cli_command(run_dir: Path, overrides: Iterable[str]) -> list[str]:
    overrides = list(overrides)
    if not any(o.startswith("evaluation.workers=") for o in overrides):
        overrides.append("evaluation.workers=1")
    return [PYTHON, "-m", "coevolve", *overrides, f"hydra.run.dir={run_dir}"]


def cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("HYDRA_FULL_ERROR", None)
    return env


def run_cli(run_dir: Path, overrides: Iterable[str], timeout: float = 120.0,
            ) -> subprocess.CompletedProcess[str]:
    """`python -m coevolve <overrides> hydra.run.dir=<run_dir>`, to completion."""
    return subprocess.run(cli_command(run_dir, overrides), cwd=ROOT, env=cli_env(),
                          capture_output=True, text=True, timeout=timeout)


def output(done: subprocess.CompletedProcess[str]) -> str:
    """What the user saw: the log goes to stdout (Hydra's console handler), errors to stderr."""
    return done.stdout + done.stderr


def start_cli(run_dir: Path, overrides: Iterable[str]) -> subprocess.Popen[str]:
    """The same command, started in its own process group (so its workers can be killed)."""
    return subprocess.Popen(cli_command(run_dir, overrides), cwd=ROOT, env=cli_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def kill_group(proc: subprocess.Popen[str]) -> None:
    """SIGKILL the whole process group (the run and any spawned workers) and reap the run."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def group_members(pgid: int) -> list[int]:
    """Live (non-zombie) processes of a process group, from /proc."""
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) "
        state, pgrp = fields[0], int(fields[2])
        if pgrp == pgid and state not in ("Z", "X"):
            members.append(int(stat.parent.name))
    return members


def rows_written(run_dir: Path) -> int:
    """Complete data rows of generations.csv now (0 while it does not exist)."""
    path = Path(run_dir) / "generations.csv"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return 0
    lines = text.split("\n")
    return max(0, len([line for line in lines[1:-1] if line]))


def wait_for_rows(proc: subprocess.Popen[str], run_dir: Path, n: int, timeout: float = 60.0,
                  poll: float = 0.005) -> int:
    """Poll until generations.csv has >= n rows; fail if the process ends or time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = rows_written(run_dir)
        if got >= n:
            return got
        if proc.poll() is not None:
            err = proc.stderr.read() if proc.stderr else ""
            raise AssertionError(f"run ended (rc {proc.returncode}) with {got} rows, before "
                                 f"{n} rows appeared:\n{err[-3000:]}")
        time.sleep(poll)
    kill_group(proc)
    raise AssertionError(f"{n} rows did not appear within {timeout} s")


# ------------------------------------------------------------------------------ reading runs
def read_table(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


def generations(run_dir: Path) -> list[dict[str, str]]:
    return read_table(Path(run_dir) / "generations.csv")[1]


def variations(run_dir: Path) -> list[dict[str, str]]:
    return read_table(Path(run_dir) / "variation.csv")[1]


def column(rows: list[dict[str, str]], name: str, kind: type = float) -> list[Any]:
    return [kind(r[name]) for r in rows]


def without_wall_clock(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK} for r in rows]


def load_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def result_files(run_dir: Path) -> dict[str, Any]:
    """Everything a run computes (the wall-clock columns aside), in comparable form."""
    run_dir = Path(run_dir)
    fields, rows = read_table(run_dir / "generations.csv")
    return {
        "generations.csv columns": fields,
        "generations.csv": without_wall_clock(rows),
        "variation.csv": (run_dir / "variation.csv").read_text(),
        "final.json": load_json(run_dir / "final.json"),
        "best_body.json": load_json(run_dir / "best_body.json"),
        "best.npz": load_npz(run_dir / "best.npz"),
    }


def assert_same_results(a: Path, b: Path) -> None:
    """Two runs computed exactly the same thing (bit for bit), wall clock aside."""
    ra, rb = result_files(a), result_files(b)
    assert ra["generations.csv columns"] == rb["generations.csv columns"]
    ga, gb = ra["generations.csv"], rb["generations.csv"]
    assert len(ga) == len(gb), f"{len(ga)} vs {len(gb)} generations"
    for i, (x, y) in enumerate(zip(ga, gb, strict=True)):
        assert x == y, f"generations.csv row {i + 1} differs:\n{x}\n{y}"
    assert ra["variation.csv"] == rb["variation.csv"]
    assert ra["final.json"] == rb["final.json"]
    assert ra["best_body.json"] == rb["best_body.json"]
    assert ra["best.npz"].keys() == rb["best.npz"].keys()
    for k, v in ra["best.npz"].items():
        w = rb["best.npz"][k]
        assert v.dtype == w.dtype and v.shape == w.shape, k
        assert np.array_equal(v, w), f"best.npz[{k!r}] differs"


# ------------------------------------------------------------------ every command on one sweep
def module(name: str, *args: str, cwd: Path, env: dict[str, str] | None = None,
           timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """`python -m <name> <args>` with this checkout's code (and `env`'s plugins) on the path."""
    return subprocess.run([PYTHON, "-m", name, *args], cwd=cwd, env=env or cli_env(),
                          capture_output=True, text=True, timeout=timeout)


def through_every_command(tmp_path: Path, overrides: Iterable[str], killed: str,
                          env: dict[str, str] | None = None) -> Path:
    """What a researcher does with a sweep of `overrides` (fixed and co-evolving runs, their
    own budget): sweep it on 2 workers; run the `killed` one (robot/condition/seed_N) again
    alone, kill it part-way and resume it to the sweep's results; then `--help` (its robot and
    optimiser listed), status, plan, render and analysis (its tables, report and figures, in
    tmp_path/figures). Returns the sweep directory."""
    overrides = [*overrides, "evaluation.workers=2", "run.checkpoint_seconds=0"]
    sweep_dir = tmp_path / "sweep"
    done = module("coevolve", "-m", *overrides, f"hydra.sweep.dir={sweep_dir}", cwd=tmp_path,
                  env=env)
    assert done.returncode == 0, output(done)[-3000:]
    robot, condition, seed = killed.split("/")
    alone = [o for o in overrides if not o.startswith(("robot=", "condition=", "seed="))]
    alone += [f"robot={robot}", f"condition={condition}", f"seed={seed.removeprefix('seed_')}"]
    again = tmp_path / "killed"
    command = [*cli_command(again, alone)]
    proc = subprocess.Popen(command, cwd=tmp_path, env=env or cli_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    wait_for_rows(proc, again, 2, timeout=120)
    kill_group(proc)
    resumed = module("coevolve", *alone, f"hydra.run.dir={again}", cwd=tmp_path, env=env)
    assert resumed.returncode == 0 and "resuming at generation" in output(resumed), \
        output(resumed)[-3000:]
    assert_same_results(again, sweep_dir / killed)

    out = tmp_path / "figures"
    readers = {  # independent readers of the finished sweep: run side by side (the suite's time)
        "help": ("coevolve", "--help"),
        "status": ("coevolve.status", str(sweep_dir)),
        "plan": ("coevolve.plan", *[o for o in overrides if "checkpoint" not in o], "--cores", "2"),
        "render": ("coevolve.render", str(sweep_dir / killed), "--size", "96x64", "--no-video"),
        "analysis": ("analysis", str(sweep_dir), "--out", str(out), "--resamples", "200",
                     "--curve-resamples", "50"),
    }
    with ThreadPoolExecutor(len(readers)) as pool:
        ran = dict(zip(readers, pool.map(lambda args: module(*args, cwd=tmp_path, env=env),
                                         readers.values()), strict=True))
    for name, done in ran.items():
        assert done.returncode == 0, f"{name}: {output(done)[-3000:]}"
    groups = dict(line.split(": ", 1) for line in ran["help"].stdout.splitlines()
                  if line.startswith(("robot: ", "es: ")))  # the config groups' choices
    chosen = {"robot": robot, **{k: v for o in overrides for k, v in [o.split("=", 1)]
                                 if k == "es"}}
    assert all(v in groups[k].split(", ") for k, v in chosen.items()), ran["help"].stdout
    assert ran["status"].stdout.count("finished") >= 2, ran["status"].stdout
    assert "campaign: 2 runs" in ran["plan"].stdout, output(ran["plan"])
    assert (sweep_dir / killed / "render" / "body.png").is_file()
    assert f"{robot}," in (out / "groups.csv").read_text() and (out / "report.md").is_file()
    assert list(out.glob("*.png")), output(ran["analysis"])[-3000:]
    return sweep_dir
