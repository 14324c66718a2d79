"""Notebook use: the loading API as docs/analysis.md shows it, and the tidy export (a runs table
with the config, long per-generation and variation tables keyed by run_id)."""

from __future__ import annotations

import re

import matplotlib
import pandas as pd
import pytest
from helpers import ROOT

from analysis import export
from analysis.load import load
from analysis.synthetic import write_sweep

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep") / "demo"
    write_sweep(root, robots=["walker", "cheetah"], conditions=["fixed", "coevolving"],
                seeds=range(3))
    return root


def test_one_directory_as_a_str_is_one_directory(sweep):
    """A str is a path, not a sequence of one-letter directories."""
    assert list(load(str(sweep)).runs["path"]) == list(load([sweep]).runs["path"])
    assert len(load(str(sweep)).runs) == 12


def test_the_tables_repeat_nothing_and_join_back(sweep, tmp_path):
    data = load(sweep)
    written = export.export([sweep], tmp_path / "out")
    assert [p.name for p in written] == ["runs.csv", "generations.csv", "variation.csv"]
    runs = pd.read_csv(tmp_path / "out" / "runs.csv")
    gens = pd.read_csv(tmp_path / "out" / "generations.csv")
    assert len(runs) == 12 and runs["run_id"].is_unique
    assert data.config_columns and set(data.config_columns) <= set(runs.columns)
    assert not set(gens.columns) & (set(data.config_columns) | {"robot", "condition", "seed"})
    assert len(gens) == len(data.generations) and gens["run_id"].isin(runs["run_id"]).all()
    wide = gens.merge(runs[["run_id", "robot", "condition", "seed", "seeding"]], on="run_id")
    theirs = data.generations.sort_values(["run_id", "generation"]).reset_index(drop=True)
    ours = wide.sort_values(["run_id", "generation"]).reset_index(drop=True)
    for column in ("robot", "condition", "seed", "steps", "best_post_eval", "seeding"):
        assert list(ours[column]) == list(theirs[column]), column
    assert gens.shape[1] < data.generations.shape[1] / 2  # the ~55 config columns are gone


def test_parquet_needs_pyarrow_or_says_so(sweep, tmp_path, monkeypatch):
    if export.importlib.util.find_spec("pyarrow") is not None:
        export.export([sweep], tmp_path / "pq", "parquet")
        back = pd.read_parquet(tmp_path / "pq" / "generations.parquet")
        assert len(back) == len(load(sweep).generations)
    monkeypatch.setattr(export.importlib.util, "find_spec", lambda name: None)
    assert export.main([str(sweep), "--out", str(tmp_path / "x"), "--format", "parquet"]) == 2


def test_no_runs_is_one_message(tmp_path, capsys):
    assert export.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 1
    assert "no runs found" in capsys.readouterr().err


def test_the_notebook_example_of_docs_analysis_runs(sweep, tmp_path, monkeypatch):
    """The worked example, as written on the page, on a sweep of the same shape."""
    page = (ROOT / "docs" / "analysis.md").read_text().split("## In a notebook", 1)[1]
    page = page.split("\n## ", 1)[0]  # this section's code only
    code = "\n".join(re.findall(r"```python\n(.*?)```", page, re.S))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "multirun").mkdir()
    (tmp_path / "multirun" / "demo").symlink_to(sweep, target_is_directory=True)
    namespace: dict = {}
    exec(compile(code, "docs/analysis.md", "exec"), namespace)
    assert (tmp_path / "walker_curves.png").is_file()
    assert (tmp_path / "tables" / "runs.csv").is_file()
