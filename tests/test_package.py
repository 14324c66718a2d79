"""coevolve is a real package: the wheel carries its configs, and a non-editable install into a
fresh virtualenv runs the `coevolve` command (help, a smoke run, a run repeated from its saved
config) with nothing from this source tree on the path."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "coevolve", "analysis", "hydra_plugins")

pytestmark = pytest.mark.slow  # builds a wheel and a virtualenv (well under a minute)


def _run(cmd: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "HYDRA_FULL_ERROR")}
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{' '.join(cmd)}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel `pip wheel .` builds, from a copy of the sources (the build writes in-tree)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(ROOT / name, src / name)
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
          "--no-index", "-w", str(tmp / "dist"), str(src)], cwd=tmp)
    (built,) = (tmp / "dist").glob("coevolve-*.whl")
    return built


@pytest.fixture(scope="module")
def fresh(wheel, tmp_path_factory) -> Path:
    """A fresh virtualenv with the wheel installed non-editable. Its dependencies come from this
    environment's site-packages (a path on sys.path, so the editable install's hook is not run):
    installing numpy, pybullet, pandas and matplotlib again would take minutes."""
    venv = tmp_path_factory.mktemp("venv") / "fresh"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=venv.parent)
    python = venv / "bin" / "python"
    site = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                cwd=venv.parent).stdout.strip()
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
          "--no-deps", "--no-index", str(wheel)], cwd=venv.parent)
    return venv


def test_the_wheel_carries_every_config_and_the_command(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    shipped = {n.removeprefix("coevolve/conf/") for n in names if n.startswith("coevolve/conf/")}
    in_tree = {p.relative_to(ROOT / "coevolve" / "conf").as_posix()
               for p in (ROOT / "coevolve" / "conf").rglob("*.yaml")}
    assert in_tree and in_tree <= shipped
    assert "__init__.py" in shipped  # Hydra reads pkg:// config dirs only from a package
    assert "hydra_plugins/coevolve_conf/__init__.py" in names  # plugins' config groups
    assert "hydra_plugins/coevolve_slurm/__init__.py" in names  # hydra/launcher=slurm
    assert not [n for n in names if n.startswith(("tests", "results", "examples"))]
    (points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(points).decode()
    assert "coevolve = coevolve.__main__:cli" in text


def test_a_fresh_venv_with_the_wheel_runs_coevolve(fresh, tmp_path):
    python, command = str(fresh / "bin" / "python"), str(fresh / "bin" / "coevolve")
    where = _run([python, "-c", "import coevolve; print(coevolve.__file__)"], cwd=tmp_path)
    assert where.stdout.strip().startswith(str(fresh)), where.stdout  # not this source tree

    shown = _run([command, "--help"], cwd=tmp_path).stdout
    for text in ("robot: chain13, chain7, cheetah, walker", "condition: coevolving, fixed",
                 "budget: demo, paper, smoke", "sigma: 0.02"):
        assert text in shown, text

    run_dir = tmp_path / "run"
    _run([command, "robot=walker", "condition=coevolving", "es.pairs=5", "budget.steps=1500",
          "evaluation.workers=1", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert (run_dir / "final.json").is_file() and (run_dir / "generations.csv").is_file()
    assert not (tmp_path / "outputs").exists()

    # the run repeated from its saved record composes that record, not the package's defaults
    saved = _run([command, "--config-dir", str(run_dir / ".hydra"), "--config-name", "config",
                  "--cfg", "job"], cwd=tmp_path).stdout
    cfg = yaml.safe_load(saved)
    assert cfg["condition"]["name"] == "coevolving" and cfg["es"]["pairs"] == 5
    assert cfg["budget"]["steps"] == 1500
