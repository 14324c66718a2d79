"""Optimisers behind one interface: the registry, the config group es=<name> (a run recorded
before it existed reads as OpenAI-ES), the plan's episodes per generation, a plugin optimiser
(docs/extending.md's). Separable CMA-ES through every command a run goes through:
tests/test_example_plugin.py (one sweep of the example robot under it)."""

from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest
from helpers import ROOT, assert_same_results, compose, generations, load_npz, run_inprocess
from omegaconf import OmegaConf

from coevolve import plan, runner
from coevolve.config import typed
from coevolve.evolution import optimisers
from coevolve.evolution.cmaes import SepCMASettings
from coevolve.evolution.es import ESSettings

STUDY_RUN = ROOT / "results" / "study" / "walker" / "fixed" / "seed_0"


def test_openai_es_is_the_default_and_sep_cmaes_is_registered():
    assert {"openai_es", "sep_cmaes"} <= set(optimisers.names())
    chosen, settings = optimisers.settings_of({"sigma": 0.05})  # no name: a run before es.name
    assert chosen is optimisers.OPENAI_ES and settings == ESSettings(sigma=0.05)
    chosen, settings = optimisers.settings_of({"name": "sep_cmaes", "popsize": 6})
    assert settings == SepCMASettings(popsize=6) and settings.population == 6
    assert "sep_cmaes" in optimisers.OPTIMISERS.origin("sep_cmaes") and \
        "coevolve" in optimisers.OPTIMISERS.origin("sep_cmaes")


def test_a_bad_setting_or_optimiser_is_named():
    with pytest.raises(ValueError, match="optimiser sep_cmaes has no setting pairs; its "
                       "settings: c1, c_sigma, cc, cmu, d_sigma, mu, popsize, sigma"):
        optimisers.settings_of({"name": "sep_cmaes", "pairs": 3})
    with pytest.raises(ValueError, match="optimiser openai_es: pairs = 0"):
        optimisers.settings_of({"pairs": 0})
    with pytest.raises(ValueError, match="unknown optimiser 'xnes'; registered: openai_es, "
                       "sep_cmaes"):
        optimisers.settings_of({"name": "xnes"})


@pytest.mark.parametrize("name", ["openai_es", "sep_cmaes"])
def test_a_typed_config_pickles_for_a_launchers_job(name):
    """joblib and submitit hand each job its config pickled: the optimiser's schema, made at
    run time, is found again by name (coevolve.config's module __getattr__)."""
    cfg = typed(compose(["robot=walker", f"es={name}"]))
    back = pickle.loads(pickle.dumps(cfg))
    assert back.es._metadata.object_type.__name__ == cfg.es._metadata.object_type.__name__
    assert OmegaConf.to_container(back) == OmegaConf.to_container(cfg)
    assert back.es.name == name


@pytest.mark.parametrize("overrides,episodes", [
    ([], 2 * 20 + 1 + 3),
    (["es.pairs=5", "evaluation.post_eval_episodes=2"], 2 * 5 + 1 + 2),
    (["es=sep_cmaes"], 40 + 1 + 3),
    (["es=sep_cmaes", "es.popsize=12"], 12 + 1 + 3),
])
def test_the_plan_counts_the_optimisers_episodes_per_generation(overrides, episodes):
    job = plan.sweep_jobs(["robot=walker", *overrides], workers=None).jobs[0]
    assert job.episodes_per_generation == episodes


def test_a_run_recorded_before_optimisers_were_registered_is_still_openai_es(tmp_path):
    """A committed study run (its config has no es.name) is the same experiment under today's
    code: its command, or its saved config, finds it finished; es=sep_cmaes is another
    experiment, refused with the key named."""
    if not (STUDY_RUN / "final.json").is_file():
        pytest.skip("no committed study run")
    run = tmp_path / "run"
    shutil.copytree(STUDY_RUN, run)
    recorded = json.loads((run / "provenance.json").read_text())
    assert "name" not in recorded["config"]["es"]
    command = [*recorded["overrides"], f"budget.steps={recorded['budget_steps']}"]  # extended
    assert run_inprocess(run, command)["status"] == "already finished"
    saved = OmegaConf.load(run / ".hydra" / "config.yaml")  # its saved config, repeated
    assert "name" not in saved.es
    assert runner.run(typed(saved), run, [])["status"] == "already finished"
    cma = [o for o in command if not o.startswith("es.")] + ["es=sep_cmaes"]  # no es.decay
    with pytest.raises(runner.RunError, match="es.name: 'openai_es' -> 'sep_cmaes'"):
        run_inprocess(run, cma)


def test_the_checkpoint_of_openai_es_keeps_its_keys():
    """The study's checkpoints (OpenAI-ES) resume with the same keys as before the interface."""
    if not (STUDY_RUN / "checkpoint.npz").is_file():
        pytest.skip("no committed study run")
    keys = {k for k in load_npz(STUDY_RUN / "checkpoint.npz") if k.startswith("es_")}
    x0 = np.zeros(3)
    made = optimisers.OPENAI_ES.start(x0, ESSettings(), seed=0)
    assert keys == {f"es_{k}" for k in made.state_dict()}


def test_the_optimiser_of_docs_extending_runs(tmp_path, monkeypatch):
    """The page's example optimiser, registered, composes as es=hill and evolves a run that
    resumes from its checkpoint to the same rows."""
    import re
    import sys
    import types

    page = (ROOT / "docs" / "extending.md").read_text().split("## An optimiser", 1)[1]
    source = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    plugin = types.ModuleType("my_optimiser")
    monkeypatch.setitem(sys.modules, "my_optimiser", plugin)
    exec(compile(source, "docs/extending.md", "exec"), plugin.__dict__)
    things = {**{o.name: o for o in optimisers.OPTIMISERS}, "hill": plugin.HILL}
    monkeypatch.setattr(optimisers.OPTIMISERS, "_things", things)
    overrides = ["robot=walker", "es=hill", "es.popsize=6", "budget.steps=600"]
    straight = run_inprocess(tmp_path / "a", overrides)
    assert straight["status"] == "finished"
    assert {r["episodes"] for r in generations(tmp_path / "a")} == {"10"}
    assert "es_x" in load_npz(tmp_path / "a" / "checkpoint.npz")
    run_inprocess(tmp_path / "b", [*overrides[:-1], "budget.steps=300"])
    run_inprocess(tmp_path / "b", overrides)  # extended from its checkpoint
    assert_same_results(tmp_path / "a", tmp_path / "b")
