"""The config layer: every robot × condition composes and validates; a bad override is refused
before anything runs, naming the key; `--help` and `--cfg job`; the workers resolver splits the
cores among the jobs a launcher runs at once; repeating a run from its saved config."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import cli_env
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from coevolve.__main__ import REPEAT_HYDRA, saved_config_args
from coevolve.config import (
    CONFIG_DIR,
    ConfigError,
    available_cores,
    plain,
    register,
    typed,
    validate,
)

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("walker", "cheetah", "chain7", "chain13")  # the paper's robots
CONDITIONS = ("fixed", "coevolving", "pre_evolved")


def composed(*overrides: str, hydra: bool = False):
    register()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides),
                       return_hydra_config=hydra)


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "coevolve", *args], cwd=cwd, env=cli_env(),
                          capture_output=True, text=True, timeout=60)


# ------------------------------------------------------------------------------- composition
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("condition", CONDITIONS)
def test_every_robot_and_condition_composes_and_validates(robot, condition):
    extra = ["condition.source_sweep=multirun/demo"] if condition == "pre_evolved" else []
    cfg = typed(composed(f"robot={robot}", f"condition={condition}", *extra))
    validate(cfg)
    resolved = plain(cfg)
    assert resolved["robot"]["name"] == robot
    assert resolved["condition"]["name"] == condition
    assert resolved["budget"]["steps"] == 3000 and resolved["seed"] == 0
    assert resolved["evaluation"]["workers"] >= 1
    assert resolved["body"]["squash"] == "tanh" and resolved["es"]["decay"] == "l2"


@pytest.mark.parametrize("budget,steps", [("smoke", 3000), ("paper", 100_000_000)])
def test_budgets(budget, steps):
    assert composed(f"budget={budget}").budget.steps == steps


@pytest.mark.parametrize("overrides,key", [
    (["es.sigmaa=0.1"], "es.sigmaa"),                       # typo'd key
    (["es.sigma=abc"], "es.sigma"),                         # wrong type
    (["budget.steps=1.5"], "budget.steps"),                 # wrong type (an int)
    (["body.squash=sigmoid"], "body.squash"),               # unknown squash
    (["budget.steps=0"], "budget.steps"),                   # non-positive budget
    (["evaluation.workers=0"], "evaluation.workers"),       # no workers
    (["+es.foo=1"], "foo"),                                 # a key the schema lacks, forced in
    (["condition=pre_evolved"], "condition.source"),        # pre-evolved without a source
    (["condition=fixed", "condition.source=x"], "condition.source"),
    (["seed=-1"], "seed"),
])
def test_bad_override_refused_before_anything_runs(tmp_path, overrides, key):
    run_dir = tmp_path / "run"
    proc = cli(*overrides, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode != 0
    assert key in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and "UserWarning" not in proc.stderr, proc.stderr
    assert not run_dir.exists(), "a run directory was made for a refused config"


def test_any_error_while_checking_a_config_is_one_config_error(monkeypatch):
    """A robot whose body cannot be built (a plugin's bug), a key left at ???: one ConfigError
    each, never another exception (Hydra turned those into a warning and made the directory)."""
    import dataclasses

    from coevolve import robots

    class Broken(robots.WALKER.body):
        def __init__(self, squash: str = "tanh", change_rate: float = 0.2,
                     start_lift: float | None = None) -> None:
            raise RuntimeError("no mesh for the torso")

    cfg = typed(composed("robot=walker"))
    with monkeypatch.context() as m:
        m.setattr(robots, "robot", lambda name: dataclasses.replace(robots.WALKER, body=Broken))
        with pytest.raises(ConfigError, match=r"could not be checked: RuntimeError: no mesh"):
            validate(cfg)
    cfg.robot.motor_coefs = "???"
    with pytest.raises(ConfigError, match=r"robot.motor_coefs has no value \(\?\?\?\)"):
        validate(cfg)


def test_bad_sweep_value_refused_before_the_sweep(tmp_path):
    proc = cli("-m", "seed=0,1", "budget.steps=-5", f"hydra.sweep.dir={tmp_path / 's'}",
               cwd=tmp_path)
    assert proc.returncode != 0 and "budget.steps=-5" in proc.stderr, proc.stderr
    assert not (tmp_path / "s").exists()


def test_unknown_robot_lists_the_options(tmp_path):
    proc = cli("robot=hexapod", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert proc.returncode != 0
    assert "robot/hexapod" in proc.stderr and "chain13" in proc.stderr


def test_help_lists_groups_and_options(tmp_path):
    proc = cli("--help", cwd=tmp_path)
    assert proc.returncode == 0
    for text in ("robot: chain13, chain7, cheetah, walker", "condition: coevolving, fixed, "
                 "pre_evolved", "budget: demo, paper, smoke", "sigma: 0.02", "squash: tanh"):
        assert text in proc.stdout, text


def test_cfg_job_prints_the_composed_config(tmp_path):
    proc = cli("robot=cheetah", "condition=coevolving", "seed=3", "--cfg", "job", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    cfg = OmegaConf.create(proc.stdout)
    assert cfg.robot.name == "cheetah" and cfg.condition.name == "coevolving" and cfg.seed == 3
    assert "hydra" not in cfg
    assert not list(tmp_path.iterdir()), "--cfg must not make directories"


def test_validate_message_names_key_and_allowed():
    cfg = typed(composed("robot=walker"))
    cfg.robot.motor_coefs = [1.0, 2.0]
    with pytest.raises(ConfigError, match=r"robot.motor_coefs has 2 values; walker has 6"):
        validate(cfg)


# ------------------------------------------------------------------------------ workers resolver
def workers_in_job(*overrides: str) -> int:
    cfg = composed(*overrides, hydra=True)
    HydraConfig.instance().set_config(cfg)
    try:
        return int(cfg.evaluation.workers)
    finally:
        HydraConfig.instance().cfg = None  # type: ignore[assignment]


def test_workers_default_to_all_cores(monkeypatch):
    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    assert workers_in_job() == len(os.sched_getaffinity(0))


def test_workers_split_among_joblib_jobs(monkeypatch):
    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    assert workers_in_job("hydra/launcher=joblib", "hydra.launcher.n_jobs=2") == 4
    assert workers_in_job("hydra/launcher=joblib", "hydra.launcher.n_jobs=3") == 2
    assert workers_in_job("hydra/launcher=joblib", "hydra.launcher.n_jobs=16") == 1
    assert workers_in_job("hydra/launcher=joblib") == 1  # n_jobs=-1: one job per core
    assert workers_in_job("hydra/launcher=local", "hydra.launcher.n_jobs=1") == 8
    local = composed("hydra/launcher=local", hydra=True)
    assert OmegaConf.to_container(local.hydra.launcher, resolve=True)["n_jobs"] == 8
    assert workers_in_job("hydra/launcher=local") == 1
    assert workers_in_job("evaluation.workers=3", "hydra/launcher=local") == 3  # explicit wins


def test_workers_follow_cpus_per_task(monkeypatch):
    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    assert workers_in_job("hydra/launcher=submitit_local",
                          "hydra.launcher.cpus_per_task=2") == 2
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "6")  # inside a Slurm job: its allocation
    assert available_cores() == 6
    assert workers_in_job("hydra/launcher=slurm") == 6
    assert workers_in_job("hydra/launcher=slurm_paper") == 6


@pytest.mark.parametrize("preset,cpus,timeout", [("slurm", 4, 60), ("slurm_paper", 8, 720)])
def test_slurm_presets(preset, cpus, timeout):
    launcher = composed(f"hydra/launcher={preset}", hydra=True).hydra.launcher
    assert launcher._target_ == "hydra_plugins.coevolve_slurm.RequeueAwareSlurmLauncher"
    assert (launcher.cpus_per_task, launcher.timeout_min) == (cpus, timeout)
    assert launcher.mem_gb >= 1 and launcher.max_num_timeout >= 1
    assert launcher.additional_parameters.requeue is True


# ------------------------------------------------------------------------- repeat from saved
def test_saved_config_dir_becomes_the_primary_config_path(tmp_path):
    saved = tmp_path / "run" / ".hydra"
    saved.mkdir(parents=True)
    (saved / "config.yaml").write_text("seed: 1\n")
    (saved / "hydra.yaml").write_text("hydra: {}\n")
    args = ["x", "--config-dir", str(saved), "--config-name", "config", "hydra.run.dir=n"]
    assert saved_config_args(args) == ["x", "--config-path", str(saved.resolve()),
                                       "--config-name", "config", "hydra.run.dir=n",
                                       *REPEAT_HYDRA]
    assert saved_config_args(["x", f"--config-dir={saved}"]) == [
        "x", "--config-path", str(saved.resolve()), *REPEAT_HYDRA]
    other = tmp_path / "experiments"  # an ordinary extra config dir is left alone
    other.mkdir()
    assert saved_config_args(["x", "-cd", str(other)]) == ["x", "-cd", str(other)]


def test_saved_config_is_typed_by_the_schema():
    saved = OmegaConf.create(plain(typed(composed("robot=cheetah"))))
    assert typed(saved).robot.name == "cheetah"
    bad = OmegaConf.create(plain(typed(composed())))
    bad.es.sigma = "abc"
    with pytest.raises(ConfigError, match="es.sigma"):
        typed(bad)
    bad = OmegaConf.create(plain(typed(composed())))
    bad.es.sigmaa = 0.1
    with pytest.raises(ConfigError, match="sigmaa"):
        typed(bad)


def test_infinite_values_are_refused_except_where_inf_means_something():
    with pytest.raises(ConfigError, match=r"robot.min_height=inf is not allowed"):
        validate(typed(composed("robot.min_height=inf")))
    with pytest.raises(ConfigError, match=r"world.plane_friction=-inf is not allowed"):
        validate(typed(composed("world.plane_friction=-inf")))
    validate(typed(composed("run.checkpoint_seconds=inf")))  # checkpoint only at the end
