"""coevolve.plan and coevolve.throughput: a sweep's projected cost against hand counts, and the
calibration that measures this machine (for real, briefly) and caches what it measured."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from helpers import PYTHON, ROOT, cli_env

from coevolve import plan, throughput
from coevolve.plan import Job
from coevolve.throughput import Speed, Throughput

# a small sweep: 2·5 candidates + centroid + 3 post-evaluations = 14 episodes of 50 steps a
# generation (700 steps); a 3000-step budget takes 5 generations (3500 steps), then the 10-episode
# re-test (500): 4000 steps and 80 episodes per run
SMALL = ["budget.steps=3000", "es.pairs=5", "world.max_steps=50"]
# 54 s per walker episode (9 + 50 × 0.9), 108 s per chain7 one: 1.2 h and 2.4 h per run on 1 core
SPEEDS = {"walker": Speed(9.0, 0.9), "chain7": Speed(18.0, 1.8)}


def test_a_run_costs_its_generations_and_re_test_by_hand():
    job = Job("walker", budget=3000, episode_steps=50, episodes_per_generation=14,
              final_episodes=10, workers=1)
    assert job.generations == 5 and job.steps == 4000
    assert job.seconds(Speed(0.01, 0.001)) == pytest.approx(80 * 0.06)
    # 4 workers: a generation's 14 episodes take 4 rounds, the re-test's 10 take 3
    wide = Job("walker", 3000, 50, 14, 10, workers=4)
    assert wide.seconds(Speed(0.01, 0.001)) == pytest.approx((5 * 4 + 3) * 0.06)
    # a budget that is a whole number of generations ends there, not one later
    assert Job("walker", 1400, 50, 14, 0, 1).generations == 2


def test_paper_budget_steps_by_hand():
    paper = Job("walker", 100_000_000, 1000, 44, 10, 1)  # 2·20 + 1 + 3 episodes of 1000 steps
    assert paper.generations == 2273  # ceil(1e8 / 44,000)
    assert paper.steps == 2273 * 44_000 + 10_000


def test_makespan_fills_the_first_free_slot_in_order():
    assert plan.makespan([3, 1, 1, 1], 2) == 3
    assert plan.makespan([1, 1, 1, 3], 2) == 4
    assert plan.makespan([2, 2, 2], 8) == 2
    assert plan.makespan([1] * 10, 1) == 10


def test_speed_model_and_the_fit_through_two_lengths():
    speed = throughput.fit(short=0.2, long=1.1, short_steps=100, long_steps=1000)
    assert speed.step_seconds == pytest.approx(0.001)
    assert speed.episode_seconds == pytest.approx(0.1)
    assert speed.steps_per_second(1000) == pytest.approx(1000 / 1.1)
    assert throughput.fit(0.1, 1.0, 100, 1000).episode_seconds == 0.0  # below 0: no fixed part


def test_sweep_jobs_compose_each_job_as_the_sweep_would():
    sweep = plan.sweep_jobs(["robot=walker,chain7", "condition=fixed,coevolving", "seed=0,1,2",
                             *SMALL, "hydra/launcher=local"], workers=None)
    assert len(sweep.jobs) == 12
    assert [j.robot for j in sweep.jobs] == ["walker"] * 6 + ["chain7"] * 6  # launch order
    assert {j.steps for j in sweep.jobs} == {4000} and {j.workers for j in sweep.jobs} == {1}
    paper = plan.sweep_jobs(["robot=chain13", "budget=paper", "evaluation.workers=4"], None)
    (job,) = paper.jobs
    assert (job.budget, job.episode_steps, job.episodes_per_generation, job.workers) == \
        (100_000_000, 1000, 44, 4)
    assert plan.sweep_jobs(["robot=chain13", "evaluation.workers=4"], workers=2).jobs[0] \
        .workers == 2


def _report(overrides, cores, *more):
    sweeps = [plan.sweep_jobs(o, None) for o in [overrides, *more]]
    return plan.report(sweeps, Throughput(SPEEDS, "hand-made speeds"), cores)


def test_report_matches_a_hand_count():
    text = _report(["robot=walker,chain7", "condition=fixed,coevolving", "seed=0,1,2", *SMALL], 2)
    assert "throughput: hand-made speeds" in text
    # walker runs 1.2 h each, chain7 2.4 h, six of each: 7.2 + 14.4 core-hours; on two cores
    # in launch order, three walker then three chain7 runs per core: 3.6 h + 7.2 h
    assert "12 runs, 1 worker(s) each, 2 at once on 2 cores: wall 10.8 h" in text
    rows = {line.split()[0]: line.split()[1:] for line in text.splitlines()
            if line.startswith("  ") and line.split()[0] in ("walker", "chain7", "total")}
    assert rows["walker"] == ["6", "2.40e4", "7.2", "1.2", "h"]
    assert rows["chain7"] == ["6", "2.40e4", "14.4", "2.4", "h"]
    assert rows["total"] == ["12", "4.80e4", "21.6", "2.4", "h"]
    assert "campaign: 12 runs, 4.80e4 environment steps, 22 core-hours; on 2 cores 10.8 h" in text
    # three cores: two walker then two chain7 runs each, 2.4 h + 4.8 h
    assert "wall 7.2 h" in _report(["robot=walker,chain7", "condition=fixed,coevolving",
                                    "seed=0,1,2", *SMALL], 3)
    assert "1000-step episodes" in text and "assumes: every episode runs its full" in text


def test_sweeps_after_one_another_add_their_wall_times():
    first = ["robot=walker", "seed=0,1", *SMALL]  # 2 walker runs at once: 1.2 h
    then = ["robot=chain7", "seed=0,1,2,3", *SMALL]  # 4 chain7 runs, 2 at once: 4.8 h
    text = _report(first, 2, then)
    assert "sweep 1: robot=walker seed=0,1" in text and "sweep 2: robot=chain7" in text
    assert "campaign: 6 runs, 2.40e4 environment steps, 12 core-hours; on 2 cores 6.0 h (the " \
        "sweeps one after another)" in text
    assert "(6 cores idle: --workers 4 would give each run more)" in _report(first, 8)


def test_cli_splits_sweeps_and_refuses_what_the_sweep_would(capsys, tmp_path, monkeypatch):
    args, groups = plan.split(["robot=walker", "--cores", "4", "--then", "robot=chain7"])
    assert args.cores == 4 and groups == [["robot=walker"], ["robot=chain7"]]
    with pytest.raises(SystemExit):
        plan.split(["robot=walker", "--then"])
    assert plan.main(["robot=walker", "es.sigmaa=0.1"]) == 2
    assert "sigmaa" in capsys.readouterr().err
    assert plan.main(["robot=hexapod"]) == 2
    assert "hexapod" in capsys.readouterr().err
    assert plan.main(["budget.steps=0"]) == 2
    assert "budget.steps=0 is not allowed" in capsys.readouterr().err
    assert plan.main(["robot=walker", "--cores", "2", "--workers", "4"]) == 2
    assert "do not fit on 2 cores" in capsys.readouterr().err


def test_throughput_from_bench_json(tmp_path, capsys):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"started": "today", "env_steps_per_s_walker": 5000.0,
                                 "rebuild_ms_walker": 3.0}))
    speeds = throughput.from_bench(bench, ["walker"])
    assert speeds.speeds["walker"] == Speed(0.003, 1 / 5000)
    assert "bench.json (make bench, today)" in speeds.source
    with pytest.raises(ValueError, match="env_steps_per_s_chain7"):
        throughput.from_bench(bench, ["chain7"])
    assert plan.main(["robot=walker", *SMALL, "--bench", str(bench), "--cores", "1"]) == 0
    walker = next(line for line in capsys.readouterr().out.splitlines()
                  if line.startswith("walker"))
    assert walker.split() == ["walker", "4,926", "4,348"]  # 1000 / (0.003 + 0.2), 100 / 0.023
    assert plan.main(["robot=chain7", "--bench", str(bench)]) == 2


def test_calibration_measures_real_episodes():
    speed = throughput.calibrate(["chain7"], short=5, long=25, bodies=1).speeds["chain7"]
    assert 1e-6 < speed.step_seconds < 0.1 and speed.episode_seconds >= 0


def test_a_skewed_calibration_is_said_and_not_cached(tmp_path, monkeypatch, capsys):
    """On a busy machine the fixed part came out 0 (clipped), the 10- and 1000-step columns were
    the same, and it was cached with no warning: a busy machine, or repeats that disagree, is
    said and not cached (the clipping alone is no sign: the next test)."""
    # CPU seconds at 10 and 1000 steps of three random brains (rows)
    noisy = np.array([[0.004, 0.5], [0.004, 0.9], [0.006, 0.4]])  # repeats ×2.3 apart
    steady = np.array([[0.0032, 0.203], [0.003, 0.2], [0.0031, 0.21]])
    monkeypatch.setattr(throughput.os, "getloadavg", lambda: (0.5, 0.5, 0.5))
    monkeypatch.setattr(throughput, "_episode_seconds", lambda *a: noisy)
    path = tmp_path / "noisy" / "throughput.json"
    speeds = throughput.cached(["walker"], path=path)
    assert any("repeats differ" in w and "not cached" in w for w in speeds.warnings)
    assert "not cached" in speeds.source and not path.exists()
    assert any(line.startswith("warning: the calibration looks skewed")
               for line in plan.report([], speeds, 2).splitlines())
    monkeypatch.setattr(throughput, "_episode_seconds", lambda *a: steady)
    assert throughput.calibrate(["walker"]).skew == ()
    monkeypatch.setattr(throughput.os, "getloadavg", lambda: (9.2, 9.0, 9.1))
    busy = throughput.cached(["walker"], path=tmp_path / "busy.json")
    assert "load average 9.2 on" in busy.warnings[0] and not (tmp_path / "busy.json").exists()


def test_a_chain_whose_first_steps_are_cheaper_is_not_called_skewed(tmp_path, monkeypatch):
    """chain13 measured here, load below the cores: every repeat's 10 first steps cost 1.1-1.4 ms
    each against 1.7 ms over 1000, so the fitted fixed part is below zero (-4.6 ms), which is
    the robot, not noise; it was called skewed, not cached, and the user told to find a quieter
    machine."""
    chain13 = np.array([[0.0112, 1.6378], [0.0120, 1.8564], [0.0139, 1.5922]])
    monkeypatch.setattr(throughput.os, "getloadavg", lambda: (0.5, 0.5, 0.5))
    monkeypatch.setattr(throughput, "_episode_seconds", lambda *a: chain13)
    path = tmp_path / "throughput.json"
    speeds = throughput.cached(["chain13"], path=path)
    assert speeds.warnings == () and path.exists()
    chain = speeds.speeds["chain13"]
    # the fixed part taken as zero: every episode length priced at the per-step cost, which is
    # slower than the 10-step episodes measured
    assert chain.episode_seconds == 0.0
    assert chain.steps_per_second(10) < 10 / chain13[:, 0].mean()


def test_calibration_is_cached_per_machine_and_code(tmp_path, monkeypatch):
    calls: list[list[str]] = []

    def fake(robots):
        calls.append(list(robots))
        return throughput.Calibration({r: Speed(0.001, 0.0002) for r in robots})

    monkeypatch.setattr(throughput, "calibrate", fake)
    path = tmp_path / "throughput.json"
    first = throughput.cached(["walker"], path=path)
    assert calls == [["walker"]] and first.speeds["walker"] == Speed(0.001, 0.0002)
    assert "calibrated on this machine" in first.source and str(path) in first.source
    throughput.cached(["walker"], path=path)
    throughput.cached(["walker", "chain13"], path=path)  # only the robot not measured yet
    assert calls == [["walker"], ["chain13"]]
    throughput.cached(["walker"], recalibrate=True, path=path)
    real_key = throughput.machine_key()
    monkeypatch.setattr(throughput, "machine_key", lambda: real_key | {"episode_code": "x"})
    throughput.cached(["walker"], path=path)  # the episode code changed: measured again
    assert calls[2:] == [["walker"], ["walker"]]
    assert json.loads(path.read_text())["key"]["episode_code"] == "x"


def test_episode_code_hash_follows_the_episode_sources():
    key = throughput.machine_key()
    assert set(key) >= {"host", "cpu", "numpy", "pybullet", "episode_code"}
    assert key == throughput.machine_key()


def test_python_m_coevolve_plan(tmp_path):
    """The command line, with a calibration cached for this machine beforehand."""
    cache = tmp_path / "coevolve" / "throughput.json"
    cache.parent.mkdir()
    robots = {r: {"episode_seconds": 0.003, "step_seconds": 0.0002, "measured": "then"}
              for r in ("walker", "chain13")}
    cache.write_text(json.dumps({"key": throughput.machine_key(), "robots": robots}))
    env = cli_env() | {"XDG_CACHE_HOME": str(tmp_path)}
    out = subprocess.run([PYTHON, "-m", "coevolve.plan", "robot=walker,chain13", "seed=0,1",
                          "budget=paper", "--cores", "4"], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"cached in {cache}" in out.stdout and "at then" in out.stdout
    assert "campaign: 4 runs, 4.00e8 environment steps" in out.stdout
