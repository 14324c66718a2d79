"""The shipped study (results/, docs/results/): the report can never drift from its data.

The tables under docs/results/ are what `make results` (the analysis of the committed run
directories) gives, byte for byte; and the study's first five seeds of fixed and co-evolving
are the decay ablation's runs of the chosen decay, continued (the same rows up to the ablation's
budget), as docs/results.md says.
"""

from __future__ import annotations

import csv
import functools
from pathlib import Path

import pandas as pd
import pytest
from helpers import ROOT

from analysis import ablation, load
from analysis.claims import claims_table
from analysis.context import Context, Options
from analysis.load import SEED_NOT_CHOSEN
from analysis.pipeline import compute
from analysis.report import stats_table
from coevolve.evolution.es import ESSettings
from coevolve.records import WALL_CLOCK_COLUMNS

RESULTS, DOCS = ROOT / "results", ROOT / "docs" / "results"
# the walker's n = 10 milestone beside the n = 20 result, once the statistics take every seed
# (issue 16): the walker's runs only, the one robot whose seeds grew
FIRST_SEEDS = DOCS / "n10"
SWEEPS = {DOCS: RESULTS / "study", FIRST_SEEDS: RESULTS / "study" / "walker"}


def _committed(path: Path) -> str:
    if not path.exists():
        pytest.skip(f"{path.relative_to(ROOT)} is not committed yet")
    return path.read_text()


def milestone(docs: Path = DOCS) -> float:
    """The budget docs/results reports (its runs.csv): the study's runs as they stood when they
    finished it, whatever they have done since."""
    with open(docs / "runs.csv", newline="") as f:
        budgets = {float(r["budget_steps"]) for r in csv.DictReader(f) if r["budget_steps"]}
    assert len(budgets) == 1, f"docs/results mixes budgets {sorted(budgets)}"
    return budgets.pop()


def analysed_seeds(docs: Path = DOCS) -> tuple[int, ...] | None:
    """The seeds docs/results' statistics take (`--seeds`, as its runs.csv records): None when
    every seed is analysed."""
    runs = pd.read_csv(docs / "runs.csv")
    left_out = runs["reason"].eq(SEED_NOT_CHOSEN)
    return tuple(sorted(runs.loc[runs["included"], "seed"].astype(int).unique())) \
        if left_out.any() else None


def _as_committed(table: pd.DataFrame, committed: str) -> None:
    """Every committed column is what the runs give, byte for byte. A table only grows at its
    end (analysis adds columns after the others), so a table committed before a column was
    added is the first columns of today's, until `make results` commits the new ones too."""
    header = committed.split("\n", 1)[0].split(",")
    assert list(table.columns[:len(header)]) == header, "a committed column moved or vanished"
    assert table[header].to_csv(index=False) == committed


@functools.cache
def _analysis(docs: Path) -> Context:
    """The statistics of the runs docs/results (or its first seeds' milestone) reports."""
    return compute(load.load([SWEEPS[docs]], milestone(docs)),
                   Options(budget=milestone(docs), seeds=analysed_seeds(docs)))


@pytest.mark.parametrize("docs", [DOCS, FIRST_SEEDS], ids=["primary", "first-seeds"])
def test_the_study_tables_are_what_its_runs_give(docs):
    """Every robot the study holds (walker, cheetah, chain7, ...): all are in these tables; and
    so for the first seeds' milestone beside them, when there is one (make results)."""
    committed = {name: _committed(docs / name) for name in ("stats.csv", "groups.csv",
                                                             "claims.csv")}
    ctx = _analysis(docs)
    _as_committed(stats_table(ctx), committed["stats.csv"])
    _as_committed(ctx.groups, committed["groups.csv"])
    _as_committed(claims_table(ctx), committed["claims.csv"])


def test_the_body_tables_are_what_the_best_bodies_give(tmp_path):
    """Figures 5 and 7's tables (how far each co-evolved body moved, gene by gene) are what the
    analysed runs' best bodies give, byte for byte; the chains' once the study holds them."""
    from analysis import bodies

    for figure in (bodies.figure5, bodies.figure7):
        result = figure(_analysis(DOCS), tmp_path)
        if result.missing:
            assert not (DOCS / f"{result.key}_bodies.csv").exists(), result.missing
            continue
        assert (tmp_path / f"{result.key}_bodies.csv").read_text() == \
            _committed(DOCS / f"{result.key}_bodies.csv")
        assert (tmp_path / f"{result.key}_bodies.md").read_text() == \
            _committed(DOCS / f"{result.key}_bodies.md")


def test_the_results_page_shows_the_tables_as_committed():
    """docs/results.md's embedded tables are the committed files (make results refreshes both)."""
    from analysis import embed

    _committed(ROOT / "docs" / "results.md")
    _, stale = embed.refresh(ROOT / "docs" / "results.md")
    assert not stale, f"docs/results.md shows stale copies of {stale}: run make results"


def test_the_decay_ablation_tables_are_what_its_runs_give():
    committed = {name: _committed(DOCS / "decay" / name)
                 for name in ("ablation_groups.csv", "ablation_tests.csv")}
    runs = load.select(load.load([RESULTS / "decay"])).included
    values = ablation.ablation_values(runs, "es.decay")
    o = Options()
    groups = ablation.summarise_levels(values, n_resamples=o.resamples, seed=o.seed,
                                       confidence=o.confidence)
    assert groups.to_csv(index=False) == committed["ablation_groups.csv"]
    assert ablation.compare_levels(values).to_csv(index=False) == committed["ablation_tests.csv"]


def _rows(path: Path, up_to: int) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        rows = [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS}
                for r in csv.DictReader(f)]
    kept = []
    for r in rows:  # up to and including the generation that crossed `up_to`
        kept.append(r)
        if int(r["steps"]) >= up_to:
            break
    return kept


def test_the_studys_first_seeds_are_the_ablation_runs_continued():
    decay = ESSettings().decay
    pairs = [(RESULTS / "decay" / decay / "walker" / c / f"seed_{s}",
              RESULTS / "study" / "walker" / c / f"seed_{s}")
             for c in ("fixed", "coevolving") for s in range(5)]
    pairs = [(a, b) for a, b in pairs if (a / "generations.csv").exists()
             and (b / "generations.csv").exists()]
    if not pairs:
        pytest.skip("the study has not adopted the ablation's runs yet")
    for ablation_run, study_run in pairs:
        budget = int(load.load([ablation_run]).runs.iloc[0]["budget_steps"])
        assert _rows(study_run / "generations.csv", budget) == _rows(
            ablation_run / "generations.csv", budget), study_run


def test_the_study_robots_replay_as_committed():
    """Every best individual of the milestone has its final re-test's returns in the committed
    episodes.csv; and per robot and condition, the run the page draws (the best mean re-test),
    replayed on its re-test episodes, gives its committed rows (lengths and returns). Each
    robot's physics is checked whatever the study holds, in a time that does not grow with its
    seeds (a chain's episodes all last 1000 steps)."""
    from analysis import showcase

    committed = _committed(DOCS / "robots" / "episodes.csv")
    runs, played = showcase.analysed_runs([RESULTS / "study"], milestone(), analysed_seeds())
    rel = {path: str(Path(path).relative_to(ROOT)) for path in played}
    table = pd.read_csv(DOCS / "robots" / "episodes.csv")
    assert set(table["path"]) == set(rel.values()), "episodes.csv is not of the analysed runs"
    for path, run in played.items():
        returns = table.loc[table["path"] == rel[path], "return"].tolist()
        assert returns == list(run.final_returns), path
    means = table.groupby(["robot", "condition", "path"], as_index=False)["return"].mean()
    drawn = set(means.loc[means.groupby(["robot", "condition"])["return"].idxmax(), "path"])
    assert {(r, c) for r, c in zip(runs["robot"], runs["condition"], strict=True)} == set(
        zip(means["robot"], means["condition"], strict=True))  # every group has its drawn run
    episodes = showcase.episodes_table(runs[[rel[p] in drawn for p in runs["path"]]], played)
    lines = committed.splitlines()
    expected = [lines[0]] + [line for line in lines[1:] if line.split(",")[3] in drawn]
    replayed = episodes.assign(path=[rel[p] for p in episodes["path"]]).to_csv(index=False)
    assert replayed.splitlines() == expected
    assert episodes["matches_final_json"].all()


CHECKS = sorted(p for p in (DOCS / "checks").glob("*") if p.is_dir())


@pytest.mark.parametrize("check", CHECKS, ids=[p.name for p in CHECKS])
def test_a_stage_check_replays_as_committed(check):
    """What docs/results.md says of a robot's episodes before its stage (make study-check-<robot>)
    is what its runs give: every re-test episode's length, return and end, replayed."""
    from analysis import showcase

    runs, played = showcase.analysed_runs([RESULTS / "checks" / check.name])
    episodes = showcase.episodes_table(runs, played)
    replayed = episodes.assign(path=[str(Path(p).relative_to(ROOT)) for p in episodes["path"]])
    assert replayed.to_csv(index=False) == (check / "episodes.csv").read_text()
    assert episodes["matches_final_json"].all()

