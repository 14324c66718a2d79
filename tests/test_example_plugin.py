"""The worked example plugin, examples/hopper/: built as a wheel and installed (into a directory
of its own on the path, so the project's environment is left as it was), it is found by every
command, and a sweep of it under sep-CMA-ES goes through all of them as a built-in robot's and
OpenAI-ES's do."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    PYTHON,
    ROOT,
    cli_env,
    generations,
    load_npz,
    through_every_command,
)

EXAMPLE = ROOT / "examples" / "hopper"
ROBOT = "hopper"  # the name the example registers (its pyproject.toml's entry point)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, str]:
    """The example installed as pip installs a package (its wheel built from a copy of the
    source, so the checkout gets no build/ directory); the environment that sees it."""
    where = tmp_path_factory.mktemp("example")
    source = shutil.copytree(EXAMPLE, where / "src")
    target = where / "site"
    done = subprocess.run([PYTHON, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--no-build-isolation", "--target", str(target), str(source)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    env = cli_env()
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(target), env.get("PYTHONPATH", "")])
    return env


def _example_body():
    sys.path.insert(0, str(EXAMPLE))
    try:
        import coevolve_hopper
    finally:
        sys.path.remove(str(EXAMPLE))
    return coevolve_hopper.Hopper()


def _geometry(mjcf: str) -> list[tuple[str, tuple[float, ...]]]:
    """Every geom's fromto and size and every joint's position and range, by name, in order."""
    out = []
    for tag in re.findall(r"<(?:geom|joint)[^>]*>", mjcf.split("<worldbody>", 1)[1]):
        name = re.search(r'name="([^"]+)"', tag).group(1)
        numbers = [float(x) for key in ("fromto", "size", "pos", "range")
                   for m in [re.search(rf' {key}="([^"]+)"', tag)] if m for x in m[1].split()]
        out.append((re.sub(r"^ignore\w*", "root", name), tuple(numbers)))
    return out


def test_the_example_body_rebuilds_pybullet_datas_model_at_zero_genes():
    import pybullet_data

    body = _example_body()
    original = (Path(pybullet_data.getDataPath()) / "mjcf" / f"{ROBOT}.xml").read_text()
    ours = body.mjcf(body.zeros())
    assert _geometry(ours) == _geometry(original)
    assert body.n_genes == 14 and len(set(body.gene_names)) == 14
    low = body.physical([-5.0] * 14)  # squashed to the ends of the ranges: ± 20 %
    assert low["leg_length"] == pytest.approx(0.5 * 0.8, rel=1e-4)


def test_no_code_outside_the_example_names_it():
    """coevolve knows the example only through its entry points: no code or config of the
    project (the package, analysis, benchmarks, scripts, build files) spells its name; the docs
    and this test refer to its path."""
    tracked = subprocess.run(["git", "ls-files", "coevolve", "analysis", "bench", "hydra_plugins",
                              "scripts", "pyproject.toml", "Makefile", ".ci"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    named = [f for f in tracked if (ROOT / f).is_file()
             and re.search(ROBOT, (ROOT / f).read_text(errors="replace"), re.I)]
    assert tracked and named == []


# one smoke sweep for the module (the suite's time): the example robot under sep-CMA-ES takes
# both of issue 17's plugins (a robot, an optimiser) through every command a built-in goes through
SWEEP = (f"robot={ROBOT}", "condition=fixed,coevolving", "es=sep_cmaes", "es.popsize=8",
         "budget.steps=1000")  # ~6 generations: the kill lands part-way


@pytest.fixture(scope="module")
def swept(installed, tmp_path_factory) -> Path:
    """The sweep, taken through every command (helpers.through_every_command asserts each)."""
    return through_every_command(tmp_path_factory.mktemp("swept"), SWEEP,
                                 killed=f"{ROBOT}/coevolving/seed_0", env=installed)


@pytest.mark.slow
def test_the_example_goes_through_every_command(swept):
    fixed, coevolving = (generations(swept / ROBOT / c / "seed_0") for c in
                         ("fixed", "coevolving"))
    assert {r["body_gene_abs_mean"] for r in fixed} == {"0.0"}
    assert all(float(r["body_gene_abs_mean"]) > 0 for r in coevolving)  # its 14 genes evolve
    figures = swept.parent / "figures"  # the analysis draws the plugin robot's figures
    assert (figures / "figure2.png").is_file()
    assert (figures / f"runs_{ROBOT}_coevolving.png").is_file()
    assert "Hopper" in (figures / "report.md").read_text()  # its label, from its registration


@pytest.mark.slow
def test_sep_cmaes_goes_through_every_command(swept):
    run = swept / ROBOT / "coevolving" / "seed_0"
    state = load_npz(run / "checkpoint.npz")
    assert {"es_mean", "es_sigma", "es_variances", "es_p_sigma", "es_p_c"} <= set(state)
    assert float(state["es_sigma"]) != 0.02 and not np.all(state["es_variances"] == 1.0)
    # 8 candidates, the mean, 3 post-evaluations
    assert {r["episodes"] for r in generations(run)} == {"12"}
    assert json.loads((run / "provenance.json").read_text())["config"]["es"]["name"] == \
        "sep_cmaes"
