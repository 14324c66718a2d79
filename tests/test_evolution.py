"""The evolution engine end to end: determinism, worker-count independence, the pre-evolved
condition, the run-directory contract of every robot x condition, the budget rule, bad input.

Runs go through `coevolve.runner.run` on a Hydra-composed config (in this process, fast) or through
`python -m coevolve` (the real user path) where the message a user sees is what is tested.
Kill-and-resume lives in test_resume.py.
"""

from __future__ import annotations

import json
import logging
import math
import re
import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    SHORT_CHAIN,
    SMALL,
    assert_same_results,
    column,
    compose,
    generations,
    load_json,
    load_npz,
    output,
    quick_overrides,
    read_table,
    result_files,
    run_cli,
    run_inprocess,
    variations,
)

from coevolve.brain import Network
from coevolve.config import plain, settings_from
from coevolve.evolution import engine
from coevolve.evolution.engine import Evolution
from coevolve.evolution.seeds import Purpose, run_stream, seed_for
from coevolve.records import GENERATION_COLUMNS, VARIATION_COLUMNS, WALL_CLOCK_COLUMNS, RunRecorder
from coevolve.robots import make_body
from coevolve.runner import RunError, load_source

ROBOTS = ("walker", "cheetah", "chain7", "chain13")  # the paper's robots
CONDITIONS = ("fixed", "coevolving", "pre_evolved")
# the columns docs/run-directory.md promises (more may be added)
CONTRACT_COLUMNS = ("generation", "steps", "fitness_best", "fitness_mean", "fitness_centroid",
                    "post_eval", "best_post_eval", "wall_time", "steps_per_second")


def variation_every(robot: str) -> int:
    return 1000 if robot.startswith("chain") else 2000


def smoke_overrides(robot: str, condition: str, seed: int = 0) -> list[str]:
    """budget=smoke (3000 steps); chains, which never fall, 1500 steps of 50-step episodes with
    3 pairs (500 steps a generation)."""
    extra = [*SHORT_CHAIN, "budget.steps=1500"] if robot.startswith("chain") else []
    return [f"robot={robot}", f"condition={condition}", f"seed={seed}", "budget=smoke",
            f"run.variation_every={variation_every(robot)}", *extra]


class SmokeRuns:
    """Finished smoke runs, made once per module and shared (a pre_evolved run takes its body
    from the co-evolving run of the same robot)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.dirs: dict[tuple[str, str], Path] = {}

    def overrides(self, robot: str, condition: str) -> list[str]:
        over = smoke_overrides(robot, condition)
        if condition == "pre_evolved":
            over.append(f"condition.source={self.get(robot, 'coevolving')}")
        return over

    def get(self, robot: str, condition: str) -> Path:
        key = (robot, condition)
        if key not in self.dirs:
            run_dir = self.root / robot / condition
            summary = run_inprocess(run_dir, self.overrides(robot, condition))
            assert summary["status"] == "finished"
            self.dirs[key] = run_dir
        return self.dirs[key]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> SmokeRuns:
    return SmokeRuns(tmp_path_factory.mktemp("smoke"))


# ------------------------------------------------------------------ 1. same seed, same run
def test_same_seed_same_run_other_seed_other_run(smoke, tmp_path):
    first = smoke.get("walker", "coevolving")
    again = tmp_path / "again"
    run_inprocess(again, smoke.overrides("walker", "coevolving"))
    assert_same_results(first, again)
    # the wall clock is recorded, and is the only thing that may differ
    assert all(float(r["wall_time"]) > 0 for r in generations(again))

    other = tmp_path / "seed1"
    run_inprocess(other, [*smoke.overrides("walker", "coevolving"), "seed=1"])
    a, b = result_files(first), result_files(other)
    assert a["generations.csv"][0]["fitness_best"] != b["generations.csv"][0]["fitness_best"]
    assert a["final.json"]["returns"] != b["final.json"]["returns"]
    assert not np.array_equal(a["best.npz"]["brain"], b["best.npz"]["brain"])
    assert a["best_body.json"]["genes"] != b["best_body.json"]["genes"]


# -------------------------------------------------- 2. whatever the number of worker processes
@pytest.mark.slow
@pytest.mark.parametrize("normaliser_fraction", [0.01, 0.2])
def test_results_do_not_depend_on_the_number_of_workers(tmp_path, normaliser_fraction):
    # several generations of uneven episode lengths (walker episodes end when it falls), so the
    # workers finish out of order; with 0.2 about a fifth of the episodes feed the normaliser
    over = ["robot=walker", "condition=coevolving", "seed=3", "budget.steps=3000", *SMALL,
            f"brain.normaliser_fraction={normaliser_fraction}", "run.variation_every=1000"]
    dirs = {}
    for workers in (1, 2, 3):
        dirs[workers] = tmp_path / f"w{workers}"
        run_inprocess(dirs[workers], [*over, f"evaluation.workers={workers}"])
    assert len(generations(dirs[1])) >= 4
    assert len(variations(dirs[1])) >= 2
    for workers in (2, 3):
        assert_same_results(dirs[1], dirs[workers])
        ck1 = load_npz(dirs[1] / "checkpoint.npz")
        ckw = load_npz(dirs[workers] / "checkpoint.npz")
        for key in ("norm_sum", "norm_sumsq", "norm_count", "es_centroid", "es_m", "es_v"):
            assert np.array_equal(ck1[key], ckw[key]), key
    if normaliser_fraction == 0.2:  # the normaliser path really ran (and changed the episodes)
        assert float(load_npz(dirs[1] / "checkpoint.npz")["norm_count"]) > 100
        stds = {tuple(load_npz(d / "best.npz")["norm_std"]) for d in dirs.values()}
        assert len(stds) == 1


# -------------------------------------------------------------------------- 4. pre-evolved
def _spy_first_centroid(cfg_overrides: list[str], run_dir: Path) -> tuple[np.ndarray, Evolution]:
    """Run the engine (as the runner would) and return the centroid the first generation used."""
    resolved = plain(compose([*cfg_overrides, "evaluation.workers=1"]))
    src = resolved["condition"]["source"]
    source = load_source(Path(src), resolved) if src else None
    settings = settings_from(resolved, source)
    seen: list[np.ndarray] = []

    class Spy(Evolution):
        def _generation(self, pool, ahead):
            seen.append(self.es.centroid)
            return super()._generation(pool, ahead)

    evo = Spy(settings, run_dir, RunRecorder(run_dir, settings.robot, settings.squash,
                                             dict(settings.body_options)))
    evo.run()
    return seen[0], evo


@pytest.mark.parametrize("squash", ["tanh", "clip"])
def test_pre_evolved_freezes_the_source_body_and_starts_a_fresh_brain(tmp_path, squash):
    source = tmp_path / "source"
    # large genes would hide a squash mix-up: clip and tanh agree near 0, so make them move
    src_over = ["robot=walker", "condition=coevolving", "seed=0", "budget.steps=1200", *SMALL,
                f"body.squash={squash}", "es.sigma=0.5", "es.stepsize=0.3"]
    run_inprocess(source, src_over)
    src_body = load_json(source / "best_body.json")
    src_best = load_npz(source / "best.npz")
    assert src_body["squash"] == squash
    assert np.abs(src_best["body_genes"]).max() > 0.5  # far enough out for tanh != clip

    pre = tmp_path / "pre"
    pre_over = ["robot=walker", "condition=pre_evolved", f"condition.source={source}",
                "seed=0", "budget.steps=600", *SMALL]
    done = run_cli(pre, pre_over)
    assert done.returncode == 0, output(done)[-3000:]
    body = load_json(pre / "best_body.json")
    assert body["physical"] == src_body["physical"]  # exactly, squashed as in the source
    assert body["squash"] == squash
    assert np.array_equal(load_npz(pre / "best.npz")["body_genes"], src_best["body_genes"])
    assert load_json(pre / "provenance.json")["source"]["dir"] == str(source.resolve())
    frozen = float(np.abs(src_best["body_genes"]).mean())
    assert column(generations(pre), "body_gene_abs_mean") == pytest.approx(
        [frozen] * len(generations(pre)), rel=1e-12)
    assert all(float(v["body_variation"]) == 0.0 for v in variations(pre))

    # the brain is fresh: the first centroid is the seed's initial brain, not the source's best
    first, evo = _spy_first_centroid([*pre_over, "budget.steps=1"], tmp_path / "spy")
    net = Network(evo.network.n_in, evo.network.n_out, evo.s.hidden)
    fresh = net.init_params(np.random.default_rng(seed_for(evo.s.stream, Purpose.BRAIN_INIT)))
    assert first.shape == (net.n_params,)  # only the brain evolves
    assert np.array_equal(first, fresh)
    assert np.abs(first - src_best["brain"]).max() > 1e-3


# ---------------------------------------------------------------- seeds across conditions
def test_conditions_with_one_seed_share_no_draw_unless_paired(tmp_path):
    """The tests compare conditions as independent samples: by default a seed's fixed and
    co-evolving runs start from different networks and face different episodes."""
    first = {}
    for seeding in ("independent", "paired"):
        for condition in ("fixed", "coevolving"):
            over = ["robot=walker", f"condition={condition}", "seed=4", "budget.steps=1",
                    f"seeding={seeding}", *SMALL]
            centroid, evo = _spy_first_centroid(over, tmp_path / f"{seeding}_{condition}")
            first[seeding, condition] = centroid[: evo.genome.n_brain], evo.s.stream
    (f_brain, f_stream), (c_brain, c_stream) = first["independent", "fixed"], first[
        "independent", "coevolving"]
    assert f_stream != c_stream and not np.array_equal(f_brain, c_brain)
    assert seed_for(f_stream, Purpose.EPISODE, 0, 0).generate_state(4).tolist() != seed_for(
        c_stream, Purpose.EPISODE, 0, 0).generate_state(4).tolist()
    (pf_brain, pf_stream), (pc_brain, pc_stream) = first["paired", "fixed"], first[
        "paired", "coevolving"]
    assert pf_stream == pc_stream == (4,) and np.array_equal(pf_brain, pc_brain)


def test_condition_salts_never_change():
    """Every committed result depends on these words: changing one is a new experiment."""
    assert [run_stream(7, c) for c in ("fixed", "coevolving", "pre_evolved")] == [
        (7, 1), (7, 2), (7, 3)]
    assert run_stream(7, "coevolving", "paired") == (7,)
    with pytest.raises(ValueError, match="seeding 'crossed' is not allowed"):
        run_stream(7, "fixed", "crossed")  # type: ignore[arg-type]


def _finished_source(tmp_path: Path, robot: str = "walker", condition: str = "coevolving") -> Path:
    run_dir = tmp_path / f"{robot}_{condition}"
    run_inprocess(run_dir, [f"robot={robot}", f"condition={condition}", "budget.steps=200",
                            *quick_overrides(robot), "world.max_steps=20"])
    return run_dir


def _refusal(tmp_path: Path, source: Path, robot: str = "walker") -> str:
    run_dir = tmp_path / "refused"
    done = run_cli(run_dir, [f"robot={robot}", "condition=pre_evolved",
                             f"condition.source={source}", "budget.steps=200"])
    assert done.returncode != 0
    assert not (run_dir / "generations.csv").exists()
    return output(done)


def test_pre_evolved_refuses_a_missing_source(tmp_path):
    err = _refusal(tmp_path, tmp_path / "nowhere")
    assert f"condition.source={tmp_path / 'nowhere'}: no such run directory" in err


def test_pre_evolved_refuses_an_unfinished_source(tmp_path):
    source = _finished_source(tmp_path)
    prov = load_json(source / "provenance.json")
    prov["status"] = "running"  # as a killed run leaves it
    (source / "provenance.json").write_text(json.dumps(prov))
    err = _refusal(tmp_path, source)
    assert f"condition.source={source} is not finished (status: running)" in err
    assert "re-run its command to resume it" in err

    prov["status"] = "finished"  # said finished, but its final re-test is missing
    (source / "provenance.json").write_text(json.dumps(prov))
    (source / "final.json").unlink()
    assert "is not finished" in _refusal(tmp_path, source)


def test_pre_evolved_refuses_another_robots_run(tmp_path):
    source = _finished_source(tmp_path, robot="cheetah")
    err = _refusal(tmp_path, source, robot="walker")
    assert f"condition.source={source} is a cheetah run; this run's robot is walker" in err


def test_pre_evolved_refuses_a_fixed_run(tmp_path):
    source = _finished_source(tmp_path, condition="fixed")
    err = _refusal(tmp_path, source)
    assert f"condition.source={source} is a fixed run; pre_evolved needs a co-evolving run" in err


def test_pre_evolved_refuses_a_directory_that_is_not_a_run(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunError, match="not a coevolve run"):
        run_inprocess(tmp_path / "pre", ["condition=pre_evolved",
                                         f"condition.source={tmp_path / 'empty'}"])


# -------------------------------------------------- 5. every robot x condition, the contract
@pytest.mark.parametrize("condition", CONDITIONS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_smoke_run_writes_the_contracted_files(smoke, robot, condition):
    run_dir = smoke.get(robot, condition)
    cfg = plain(compose(smoke.overrides(robot, condition)))
    budget = cfg["budget"]["steps"]

    prov = load_json(run_dir / "provenance.json")
    assert (prov["status"], prov["robot"], prov["condition"]) == ("finished", robot, condition)
    assert prov["error"] is None and prov["ended"] is not None
    assert (run_dir / "checkpoint.npz").exists()

    fields, rows = read_table(run_dir / "generations.csv")
    assert tuple(fields) == GENERATION_COLUMNS
    assert set(CONTRACT_COLUMNS) <= set(fields)
    assert column(rows, "generation", int) == list(range(1, len(rows) + 1))
    steps = column(rows, "steps", int)
    assert all(b > a for a, b in zip(steps, steps[1:], strict=False))
    assert steps[-1] >= budget and (len(steps) == 1 or steps[-2] < budget)
    assert prov["steps_done"] == steps[-1]
    post, best = column(rows, "post_eval"), column(rows, "best_post_eval")
    assert best == list(np.maximum.accumulate(post))
    for name in ("fitness_best", "fitness_mean", "fitness_centroid", "post_eval",
                 "wall_time", "steps_per_second"):
        assert all(math.isfinite(v) for v in column(rows, name)), name
    assert all(fb >= fm for fb, fm in zip(column(rows, "fitness_best"),
                                          column(rows, "fitness_mean"), strict=True))
    assert all(v > 0 for v in column(rows, "steps_per_second"))

    final = load_json(run_dir / "final.json")
    assert final["episodes"] == 10 and len(final["returns"]) == 10 and len(final["seeds"]) == 10
    assert all(math.isfinite(r) for r in final["returns"])
    assert final["mean"] == pytest.approx(np.mean(final["returns"]))
    assert final["std"] == pytest.approx(np.std(final["returns"]))
    assert final["steps"] == steps[-1]
    assert final["best_post_eval"] == best[-1]

    best_npz = load_npz(run_dir / "best.npz")
    assert {"brain", "body_genes", "norm_mean", "norm_std", "generation", "post_eval"} \
        <= set(best_npz)
    assert best_npz["brain"].dtype == np.float64 and best_npz["body_genes"].dtype == np.float64
    assert float(best_npz["post_eval"]) == best[-1]
    # the best is the generation where best_post_eval first reached its final value
    assert int(best_npz["generation"]) == best.index(best[-1]) + 1

    body_json = load_json(run_dir / "best_body.json")
    squash = cfg["body"]["squash"]
    opts = dict((k, cfg["robot"][k]) for k in ("change_rate", "angle_range", "limit_range",
                                                "start_lift") if cfg["robot"].get(k) is not None)
    body = make_body(robot, squash, **opts)
    assert body_json["robot"] == robot and body_json["squash"] == squash
    assert body_json["genes"] == best_npz["body_genes"].tolist()
    assert list(body_json["physical"]) == list(body.gene_names)
    for name, value in body_json["physical"].items():
        lo, hi = body.ranges[name]
        assert lo - 1e-12 <= value <= hi + 1e-12, (name, value, lo, hi)
    if condition == "fixed":
        assert not np.any(best_npz["body_genes"])
        assert body_json["physical"] == pytest.approx(body.defaults)
    if condition == "pre_evolved":
        src = smoke.get(robot, "coevolving")
        assert body_json["physical"] == load_json(src / "best_body.json")["physical"]
    if condition == "coevolving":
        assert np.any(best_npz["body_genes"])

    # variation.csv: one row at the end of each generation whose steps crossed a multiple
    vfields, vrows = read_table(run_dir / "variation.csv")
    assert tuple(vfields) == VARIATION_COLUMNS
    every = variation_every(robot)
    crossed = [s for prev, s in zip([0, *steps], steps, strict=False)
               if s // every > prev // every]
    assert column(vrows, "steps", int) == crossed
    assert len(vrows) >= 1
    body_var = column(vrows, "body_variation")
    assert all(math.isfinite(v) and v >= 0 for v in column(vrows, "control_variation"))
    if condition == "coevolving":
        assert max(body_var) > 0
    else:
        assert body_var == [0.0] * len(vrows)
        assert column(vrows, "body_variation_centroid") == [0.0] * len(vrows)


# --------------------------------------------------------------------------- 6. the budget
class CountingPool(engine.EvaluationPool):
    """The engine's pool, recording every batch of episodes it was given."""

    batches: list[tuple[int, int]] = []  # (episodes, steps) per map call

    def map(self, tasks):
        outcomes = super().map(tasks)
        CountingPool.batches.append((len(outcomes), sum(o.steps for o in outcomes)))
        return outcomes


def _counted_run(run_dir: Path, budget: int, monkeypatch) -> list[dict[str, str]]:
    CountingPool.batches = []
    monkeypatch.setattr(engine, "EvaluationPool", CountingPool)
    run_inprocess(run_dir, ["robot=walker", "condition=coevolving", f"budget.steps={budget}",
                            "seed=3", "es.pairs=4", "evaluation.post_eval_episodes=2",
                            "evaluation.final_episodes=4"])
    return generations(run_dir)


def test_every_episode_counts_and_the_run_stops_after_the_generation_crossing_the_budget(
        tmp_path, monkeypatch):
    rows = _counted_run(tmp_path / "ref", 1500, monkeypatch)
    batches = list(CountingPool.batches)
    steps = column(rows, "steps", int)
    assert len(rows) >= 3
    assert steps[-1] >= 1500 > steps[-2]
    # per generation: 2*4 candidates + the centroid, then 2 post-evaluation episodes
    assert [b[0] for b in batches] == [9, 2] * len(rows) + [4]
    assert column(rows, "episodes", int) == [2 * 4 + 1 + 2] * len(rows)
    per_gen = [batches[2 * i][1] + batches[2 * i + 1][1] for i in range(len(rows))]
    assert steps == list(np.cumsum(per_gen))  # every evolution episode, and only those
    for r, n in zip(rows, per_gen, strict=True):
        assert float(r["episode_steps_mean"]) * int(r["episodes"]) == pytest.approx(n)
    assert load_json(tmp_path / "ref" / "final.json")["episodes"] == 4  # the re-test: not counted
    assert load_json(tmp_path / "ref" / "final.json")["steps"] == steps[-1]

    # a budget exactly reached stops there; one step more needs one more generation
    exact = _counted_run(tmp_path / "exact", steps[1], monkeypatch)
    assert column(exact, "steps", int) == steps[:2]
    more = _counted_run(tmp_path / "more", steps[1] + 1, monkeypatch)
    assert column(more, "steps", int) == steps[:3]
    # the budget changes where the run stops, nothing before
    for short in (exact, more):
        assert [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS}
                for r in short] == [{k: v for k, v in r.items()
                                     if k not in WALL_CLOCK_COLUMNS}
                                    for r in rows[:len(short)]]


def test_the_logged_rate_counts_the_steps_simulated_in_its_window(tmp_path, caplog):
    """The log's steps/s is over the last generations' wall time and the steps simulated in it.
    The generation whose candidates were computed ahead, and whose post-evaluation then runs
    alone (the budget is near), used to show all its steps over the post-evaluation's time
    alone: 44 episodes' steps over 3 episodes' time (issue 20: "152021 steps/s")."""
    caplog.set_level(logging.INFO, logger="coevolve")
    run_inprocess(tmp_path / "run", ["robot=walker", "budget.steps=8000", "seed=1"])
    rates = [float(m.group(1)) for r in caplog.records
             if (m := re.search(r"\| (\d+) steps/s \|", r.getMessage()))]
    assert len(rates) == len(generations(tmp_path / "run")) >= 5
    assert max(rates) < 3 * statistics.median(rates), rates


# --------------------------------------------------------------------------- 7. bad input
@pytest.mark.parametrize(("override", "message"), [
    ("budget.steps=0", "budget.steps=0 is not allowed: it must be > 0"),
    ("budget.steps=-3", "budget.steps=-3 is not allowed: it must be > 0"),
    ("evaluation.workers=0", "evaluation.workers=0 is not allowed: it must be >= 1"),
    ("es.sigma=nan", "es.sigma=nan is not allowed"),
])
def test_bad_input_stops_with_a_message_naming_the_key(tmp_path, override, message):
    done = run_cli(tmp_path / "run", ["robot=walker", override])
    assert done.returncode != 0
    assert message in output(done), output(done)[-2000:]
    assert not (tmp_path / "run" / "generations.csv").exists()


def _float_keys(tree: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in tree.items():
        if isinstance(v, dict):
            out += _float_keys(v, f"{prefix}{k}.")
        elif isinstance(v, float):
            out.append(f"{prefix}{k}")
    return out


def test_nan_in_any_number_of_the_config_is_refused_naming_the_key(tmp_path):
    """NaN must not sneak through any float key: refused with a message naming the key (not a
    silently different run, nor an error from deep inside the simulation)."""
    tiny = ["robot=walker", "condition=fixed", "budget.steps=1", "es.pairs=1",
            "world.max_steps=5", "evaluation.post_eval_episodes=1",
            "evaluation.final_episodes=1"]
    keys = _float_keys(plain(compose(["robot=walker", "evaluation.workers=1"])))
    assert {"es.sigma", "brain.normaliser_fraction", "world.gravity", "robot.power"} <= set(keys)
    bad: dict[str, str] = {}
    for i, key in enumerate(keys):
        try:
            run_inprocess(tmp_path / str(i), [*tiny, f"{key}=nan"])
        except Exception as err:
            if key not in str(err):
                bad[key] = f"refused without naming the key: {type(err).__name__}: {err}"[:160]
        else:
            bad[key] = "accepted: the run finished"
    assert not bad, "NaN not refused by name:\n" + "\n".join(f"  {k}: {v}"
                                                            for k, v in bad.items())


@pytest.mark.parametrize("value", ["-0.5", "1.5"])
def test_normaliser_fraction_outside_0_1_is_refused(tmp_path, value):
    with pytest.raises(ValueError, match="brain.normaliser_fraction"):
        run_inprocess(tmp_path / "run", ["robot=walker", "budget.steps=1", "es.pairs=1",
                                         "world.max_steps=5",
                                         f"brain.normaliser_fraction={value}"])


def test_a_finished_run_is_never_overwritten_by_another_experiment(smoke, tmp_path):
    run_dir = tmp_path / "copy"
    shutil.copytree(smoke.get("walker", "fixed"), run_dir)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    with pytest.raises(RunError, match=r"holds another experiment.*seed: 0 -> 1"):
        run_inprocess(run_dir, [*smoke.overrides("walker", "fixed"), "seed=1"])
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before
