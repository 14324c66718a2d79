"""Plugins: a robot registered by another package (entry points, its own config group) is found by
`--help`, `--cfg job` and runs, in the main process and in every spawned worker; a registration
that cannot be used is refused naming the package, the entry point and what it lacks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
from helpers import ROOT, SMALL, assert_same_results, generations, output

from coevolve import registry, robots
from coevolve.registry import PluginError, Registry

PLUGIN = '''
"""A walker on stilts: the paper's Walker2D body with a longer leg, registered from outside."""
from coevolve.body import Walker
from coevolve.body.genes import relative
from coevolve.robots import WALKER, Robot
import dataclasses


class Stilt(Walker):
    robot = "stilt"

    def __init__(self, squash="tanh", change_rate=0.2, start_lift=0.0, stilt=0.3):
        self.stilt = stilt
        super().__init__(squash, change_rate, start_lift)

    def make_genes(self):
        genes = list(super().make_genes())
        genes[2] = relative("leg_length", 0.50 + self.stilt, self.rate)
        return tuple(genes)


STILT = Robot("stilt", Stilt, dataclasses.replace(WALKER.task, robot="stilt"), label="Stilt walker")
NOT_A_ROBOT = "stilt"


from dataclasses import dataclass
import numpy as np
from coevolve.evolution.conditions import Condition


@dataclass(frozen=True)
class BodyFirst(Condition):
    """The body evolves with the brain for the first body_steps steps, then stays."""
    body_steps: int = 1_000_000

    def mask(self, steps, n_brain, n_body):
        if steps < self.body_steps:
            return None
        return np.r_[np.ones(n_brain, bool), np.zeros(n_body, bool)]


BODY_FIRST = BodyFirst("body_first", salt=101, label="body first", evolves_body=True)
'''
CONFIG = '''
name: stilt
change_rate: 0.2
start_lift: 0.0
power: 0.4
motor_coefs: [100.0, 100.0, 30.0, 100.0, 100.0, 30.0]
min_height: 0.8
max_pitch: 1.0
options: {stilt: 0.3}
'''


def make_plugin(where: Path, robots_group: str = "stilt = stilt_plugin:STILT") -> Path:
    """An installed plugin package, as pip leaves one: the module, its config group files and
    its metadata (the entry points) in a directory on the path."""
    package = where / "stilt_plugin"
    (package / "conf" / "robot").mkdir(parents=True)
    (package / "__init__.py").write_text(PLUGIN)
    (package / "conf" / "__init__.py").write_text("")
    (package / "conf" / "robot" / "stilt.yaml").write_text(CONFIG)
    (package / "conf" / "condition").mkdir()
    (package / "conf" / "condition" / "body_first.yaml").write_text(
        "name: body_first\noptions: {body_steps: 1000000}\n")
    meta = where / "stilt_plugin-1.0.dist-info"
    meta.mkdir()
    (meta / "METADATA").write_text("Metadata-Version: 2.1\nName: stilt-plugin\nVersion: 1.0\n")
    (meta / "entry_points.txt").write_text(textwrap.dedent(f"""\
        [coevolve.robots]
        {robots_group}

        [coevolve.conditions]
        body_first = stilt_plugin:BODY_FIRST

        [coevolve.conf]
        stilt = stilt_plugin.conf
        """))
    return where


def plugin_env(plugin_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(plugin_dir), env.get("PYTHONPATH", "")])
    env.pop("HYDRA_FULL_ERROR", None)
    return env


def coevolve(plugin_dir: Path, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coevolve", *args], cwd=plugin_dir,
                          env=plugin_env(plugin_dir), capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def plugin(tmp_path_factory) -> Path:
    return make_plugin(tmp_path_factory.mktemp("plugin"))


# ------------------------------------------------------------------------------ in-process
def fake(monkeypatch, *points: tuple[str, str]) -> Registry:
    """A robot registry that reads these (name, value) entry points instead of the installed."""
    eps = [EntryPoint(name, value, "coevolve.robots") for name, value in points]
    monkeypatch.setattr(registry, "entry_points", lambda group: eps)
    return Registry("robot", "coevolve.robots", robots.Robot, robots._lacks)


def test_the_paper_robots_are_registered_with_their_facts():
    assert set(robots.names()) >= {"walker", "cheetah", "chain7", "chain13"}
    walker = robots.robot("walker")
    assert (walker.n_motors, walker.label, walker.option_names) == (
        6, "Walker2D", ("change_rate", "start_lift"))
    assert robots.robot("chain13").n_motors == 12
    assert "coevolve" in robots.ROBOTS.origin("chain7")


@pytest.mark.parametrize("value,message", [
    ("coevolve.robots:nothing_here", r"entry point coevolve.robots: walker = "
     r"coevolve.robots:nothing_here\) does not load: AttributeError"),
    ("coevolve.robots:PAPER_BODY_KEYS",
     r"is a tuple, not a coevolve robot \(coevolve.robots.Robot"),
    ("coevolve.robots:CHEETAH", r"registers a robot named 'cheetah'; the entry point's name must"),
])
def test_a_registration_that_cannot_be_used_is_named(monkeypatch, value, message):
    with pytest.raises(PluginError, match=message):
        fake(monkeypatch, ("walker", value)).names()


def test_a_robot_lacking_a_label_or_the_right_task_says_so(monkeypatch, tmp_path):
    import dataclasses

    monkeypatch.setattr(robots, "UNLABELLED", dataclasses.replace(
        robots.WALKER, label="", task=robots.CHEETAH.task), raising=False)
    with pytest.raises(PluginError, match=r"the robot 'walker' has the task of 'cheetah'; has no "
                       "label"):
        fake(monkeypatch, ("walker", "coevolve.robots:UNLABELLED")).names()


def test_a_robot_registered_twice_names_both(monkeypatch):
    with pytest.raises(PluginError, match="robot 'walker' is registered twice"):
        fake(monkeypatch, ("walker", "coevolve.robots:WALKER"),
             ("walker", "coevolve.robots:WALKER")).names()


def test_an_unknown_robot_lists_the_registered_ones():
    with pytest.raises(PluginError, match=r"unknown robot 'hexapod'; registered: .*walker.*"
                       "entry-point group coevolve.robots"):
        robots.robot("hexapod")


def test_a_body_option_the_body_does_not_take_is_named():
    with pytest.raises(ValueError, match="walker: its body takes no option angle_range; it takes "
                       "change_rate, start_lift"):
        robots.make_body("walker", angle_range=1.0)


# ---------------------------------------------------------------------- a plugin, for real
@pytest.mark.slow
def test_help_and_cfg_show_a_plugin_robot(plugin):
    shown = coevolve(plugin, "--help")
    assert shown.returncode == 0, output(shown)
    assert "robot: chain13, chain7, cheetah, stilt, walker" in shown.stdout
    assert "condition: body_first, coevolving, fixed, pre_evolved" in shown.stdout
    job = coevolve(plugin, "robot=stilt", "robot.options.stilt=0.4", "--cfg", "job")
    assert job.returncode == 0, output(job)
    assert "name: stilt" in job.stdout and "stilt: 0.4" in job.stdout


@pytest.mark.slow
def test_a_plugin_robot_runs_on_two_spawned_workers_as_on_one(plugin, tmp_path):
    runs = {}
    for workers in (1, 2):
        runs[workers] = tmp_path / f"w{workers}"
        done = coevolve(plugin, "robot=stilt", "condition=coevolving", *SMALL,
                        "budget.steps=1200", f"evaluation.workers={workers}",
                        f"hydra.run.dir={runs[workers]}")
        assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(runs[1], runs[2])
    leg = json.loads((runs[1] / "best_body.json").read_text())["physical"]["leg_length"]
    assert 0.64 <= leg <= 0.96  # the stilt's 0.8 m ± 20 %, not the walker's 0.5 m


@pytest.mark.slow
def test_a_bad_plugin_option_is_refused_before_anything_runs(plugin, tmp_path):
    done = coevolve(plugin, "robot=stilt", "+robot.options.stilts=1",
                    f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode != 0
    assert "stilt: its body takes no option stilts" in done.stderr, done.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_broken_plugin_is_named_in_one_line(tmp_path):
    broken = make_plugin(tmp_path, robots_group="stilt = stilt_plugin:NOT_A_ROBOT")
    done = coevolve(broken, "robot=stilt", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode != 0
    assert ("stilt-plugin (entry point coevolve.robots: stilt = stilt_plugin:NOT_A_ROBOT) is a "
            "str, not a coevolve robot") in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.slow
def test_a_plugin_condition_freezes_the_body_when_its_mask_says(plugin, tmp_path):
    """body_first: body and brain evolve for 1200 steps, then the brain alone; the same rows on
    1 and 2 workers (its generations are evaluated one at a time)."""
    runs = {}
    for workers in (1, 2):
        runs[workers] = tmp_path / f"w{workers}"
        done = coevolve(plugin, "robot=walker", "condition=body_first",
                        "condition.options.body_steps=1200", *SMALL, "budget.steps=2000",
                        f"evaluation.workers={workers}", f"hydra.run.dir={runs[workers]}")
        assert done.returncode == 0, output(done)[-3000:]
    assert_same_results(runs[1], runs[2])
    rows = [{k: float(v) for k, v in r.items() if k != "post_eval_source"}
            for r in generations(runs[1])]
    pairs = list(zip(rows, rows[1:], strict=False))  # b's generation starts at a's steps
    moving = [(a, b) for a, b in pairs if a["steps"] < 1200]
    frozen = [(a, b) for a, b in pairs if a["steps"] >= 1200]
    assert moving and frozen
    assert all(a["body_gene_abs_mean"] != b["body_gene_abs_mean"] for a, b in moving)
    assert all(a["body_gene_abs_mean"] == b["body_gene_abs_mean"] for a, b in frozen)
    assert all(a["weight_size"] != b["weight_size"] for a, b in frozen)  # the brain moves on


def test_a_condition_option_it_does_not_have_is_named():
    from coevolve.evolution.conditions import FIXED

    with pytest.raises(ValueError, match="condition fixed has no option body_steps; its "
                       "options: none"):
        FIXED.configured({"body_steps": 3})
