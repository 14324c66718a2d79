"""Provenance: every run writes provenance.json; `python -m coevolve.provenance` prints one row
per run and the config keys that differ, and warns on mixed code versions or dirty trees."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import cli_env

from coevolve import provenance

pytestmark = pytest.mark.slow

KEYS = ("status", "error", "robot", "condition", "seed", "budget_steps", "steps_done", "git",
        "packages", "platform", "host", "command", "started", "ended", "config", "overrides")


def review(*paths: Path, json_out: bool = False) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "coevolve.provenance", *map(str, paths),
                           *(["--json"] if json_out else [])],
                          env=cli_env(), capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """walker fixed and coevolving, seed 0, es.sigma 0.02 and 0.05: one sweep command (so one
    code version, whatever is committed meanwhile)."""
    root = tmp_path_factory.mktemp("prov")
    env = cli_env()
    proc = subprocess.run(
        [sys.executable, "-m", "coevolve", "-m", "robot=walker", "condition=fixed,coevolving",
         "seed=0", "es.sigma=0.02,0.05", "budget=smoke", "evaluation.workers=1", "es.pairs=3",
         "hydra.sweep.subdir=${robot.name}/${condition.name}/seed_${seed}/sigma_${es.sigma}",
         f"hydra.sweep.dir={root / 'multirun'}"],
        cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root / "multirun"


def test_every_run_writes_provenance(runs):
    dirs = provenance.find_runs([runs])
    assert len(dirs) == 4
    for d in dirs:
        p = json.loads((d / "provenance.json").read_text())
        assert set(KEYS) <= set(p)
        assert p["status"] == "finished" and p["ended"] >= p["started"]
        assert set(p["git"]) == {"commit", "dirty"}
        assert {"python", "numpy", "pybullet", "hydra-core"} <= set(p["packages"])
        assert p["command"][1:3] == ["-m", "coevolve"]
        assert p["config"]["robot"]["name"] == p["robot"] == "walker"


def test_review_lists_runs_and_differing_keys(runs):
    proc = review(runs)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ["robot", "condition", "seed", "status", "steps",
                                "best_post_eval", "commit", "dirty"]
    rows = [line.split() for line in lines[1:5]]
    assert sorted((r[0], r[1], r[2], r[3]) for r in rows) == [
        ("walker", "coevolving", "0", "finished")] * 2 + [("walker", "fixed", "0", "finished")] * 2
    for r in rows:
        assert int(r[4]) >= 3000 and float(r[5]) == float(r[5])
    out = proc.stdout
    assert "differ between runs of one robot and condition:\n  es.sigma: 0.02, 0.05" in out
    assert "with the robot, condition or seed: condition.name\n" in out
    assert "code versions" not in out  # one commit
    # a single run directory works too
    one = review(runs / "walker" / "fixed" / "seed_0" / "sigma_0.02")
    assert one.returncode == 0 and len(one.stdout.splitlines()) >= 2


def test_review_warns_on_mixed_code_versions_and_dirty_trees(runs, tmp_path):
    sweep = shutil.copytree(runs, tmp_path / "multirun")
    path = sweep / "walker" / "fixed" / "seed_0" / "sigma_0.05" / "provenance.json"
    p = json.loads(path.read_text())
    p["git"] = {"commit": "0123456789abcdef0123456789abcdef01234567", "dirty": True}
    path.write_text(json.dumps(p))
    path = sweep / "walker" / "coevolving" / "seed_0" / "sigma_0.02" / "provenance.json"
    p = json.loads(path.read_text())
    p["resumes"] = [{"at": p["started"], "git": {"commit": "fedcba98765432100000", "dirty": False}}]
    path.write_text(json.dumps(p))
    proc = review(sweep)
    assert proc.returncode == 0, proc.stderr
    assert "warning: runs come from 3 code versions" in proc.stdout, proc.stdout
    assert "0123456789" in proc.stdout and "fedcba9876" in proc.stdout
    assert "coevolving/seed_0/sigma_0.02 was resumed under other code" in proc.stdout
    assert "ran from a dirty work tree" in proc.stdout
    data = json.loads(review(sweep, json_out=True).stdout)
    assert len(data["runs"]) == 4 and "es.sigma" in data["differing"]
    assert any("code versions" in w for w in data["warnings"])


def test_review_names_failed_runs_and_missing_dirs(runs, tmp_path):
    sweep = shutil.copytree(runs, tmp_path / "multirun")
    path = sweep / "walker" / "fixed" / "seed_0" / "sigma_0.02" / "provenance.json"
    p = json.loads(path.read_text())
    p |= {"status": "failed", "error": "RuntimeError: NaN in observations"}
    path.write_text(json.dumps(p))
    proc = review(sweep)
    assert "failed" in proc.stdout and "RuntimeError: NaN in observations" in proc.stdout
    missing = review(tmp_path / "nowhere")
    assert missing.returncode == 2 and "no such directory" in missing.stderr


def test_runs_are_listed_in_numeric_seed_order(tmp_path):
    """seed_10 after seed_9, not after seed_1: the review's table is read down by seed."""
    for seed in (10, 2, 1, 9):
        run = tmp_path / "walker" / "fixed" / f"seed_{seed}"
        run.mkdir(parents=True)
        (run / "provenance.json").write_text("{}")
    names = [d.name for d in provenance.find_runs([tmp_path])]
    assert names == ["seed_1", "seed_2", "seed_9", "seed_10"]


def test_review_sets_apart_keys_that_cannot_change_a_result(runs, tmp_path):
    """A run made with the Python loop or another worker count computed the same rows: the
    review lists such keys apart from the differences of experiment."""
    sweep = shutil.copytree(runs, tmp_path / "multirun")
    path = sweep / "walker" / "fixed" / "seed_0" / "sigma_0.05" / "provenance.json"
    p = json.loads(path.read_text())
    p["config"]["world"]["loop"] = "python"
    path.write_text(json.dumps(p))
    out = review(sweep).stdout
    experiment, _, harmless = out.partition("but cannot change a result")
    assert "es.sigma: 0.02, 0.05" in experiment and "world.loop" not in experiment
    assert 'world.loop: "compiled", "python"' in harmless, out


def test_a_run_directory_committed_beside_the_code_does_not_make_the_tree_dirty(tmp_path):
    """A study commits its runs into the repository and keeps running: their files change all
    the time, and each new run would be flagged as made from a dirty tree. Only the code a run
    computes with counts."""
    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    for name in ("coevolve/engine.py", "results/study/seed_0/generations.csv", "manual/x.md"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("1\n")
    git("init", "-q")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    def state() -> dict:
        provenance.git_state.cache_clear()  # a process asks once; here the tree changes
        return provenance.git_state(tmp_path)

    assert state()["dirty"] is False
    (tmp_path / "results/study/seed_0/generations.csv").write_text("1\n2\n")
    (tmp_path / "manual/x.md").write_text("2\n")
    assert state()["dirty"] is False
    (tmp_path / "coevolve/engine.py").write_text("2\n")
    now = state()
    assert now["dirty"] is True and len(now["commit"]) == 40
