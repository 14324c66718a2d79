"""Every robot × condition computes, through the real command line, exactly what it computed at
commit 08eadad (tests/golden/, recorded by tests/golden_runs.py and tests/golden_episodes.py before
issue 12's speed work), with one worker and with two: a study running on the old code can continue
on this one unchanged."""

from __future__ import annotations

from pathlib import Path

import golden_episodes
import golden_runs
import pytest

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("robot", golden_episodes.ROBOTS)
def test_a_worker_runs_the_golden_episodes(robot):
    assert golden_episodes.episodes(robot) == golden_episodes.load()[robot]


def _check(run_dir: Path, robot: str, condition: str) -> None:
    diffs = golden_runs.differences(golden_runs.load(robot, condition),
                                    golden_runs.summary(run_dir))
    assert not diffs, f"{robot} {condition} differs from its golden run:\n" + "\n".join(diffs[:20])


@pytest.mark.parametrize("robot", golden_runs.ROBOTS)
def test_every_condition_is_bit_identical_to_its_golden_run(robot, tmp_path):
    source = golden_runs.run(tmp_path / "coevolving", robot, "coevolving")
    _check(source, robot, "coevolving")
    for condition in ("fixed", "pre_evolved"):
        run_dir = golden_runs.run(tmp_path / condition, robot, condition, source)
        _check(run_dir, robot, condition)


@pytest.mark.parametrize(("robot", "condition"), [("walker", "coevolving"), ("chain7", "fixed")])
def test_two_workers_compute_the_golden_run(robot, condition, tmp_path):
    run_dir = golden_runs.run(tmp_path / "run", robot, condition, workers=2)
    _check(run_dir, robot, condition)
