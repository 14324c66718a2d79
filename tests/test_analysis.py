"""analysis/: loading, step grid, statistics, figures and report, on synthetic run directories."""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis import figures as figmod
from analysis import grid, load, stats
from analysis import report as report_mod
from analysis.__main__ import main
from analysis.context import FigureResult, Options
from analysis.pipeline import analyse, compute
from analysis.synthetic import write_run, write_sweep

FAST = Options(resamples=500, curve_resamples=200, grid_points=20)
ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- bootstrap CI


def test_ci_coverage_is_close_to_nominal_90_percent():
    # 400 independent samples of n = 20 from N(5, 2); one vectorised call, one column per draw
    rng = np.random.default_rng(12345)
    x = rng.normal(5.0, 2.0, size=(20, 400))
    ci = stats.bootstrap_mean_ci(x, n_resamples=1000, rng=7)
    covered = (ci.low <= 5.0) & (ci.high >= 5.0)
    assert set(ci.method) == {"BCa"}
    assert 0.85 <= covered.mean() <= 0.95
    np.testing.assert_allclose(ci.mean, x.mean(axis=0))
    assert np.all(ci.low < ci.mean) and np.all(ci.mean < ci.high)


def test_ci_equals_scipy_bca_on_one_column():
    x = np.random.default_rng(0).gamma(2.0, 3.0, size=15)
    ours = stats.bootstrap_mean_ci(x, n_resamples=999, rng=np.random.default_rng(42))
    ref = sps.bootstrap(
        (x,), np.mean, n_resamples=999, confidence_level=0.9, method="BCa",
        rng=np.random.default_rng(42),
    ).confidence_interval
    assert ours.method[0] == "BCa"
    np.testing.assert_allclose([ours.low[0], ours.high[0]], [ref.low, ref.high], rtol=1e-12)


def test_ci_degenerate_columns():
    x = np.full((6, 4), np.nan)
    x[:, 0] = 3.5  # all equal: the CI is the value itself
    x[0, 1] = 7.0  # one value: mean, no CI
    # column 2: no value at all
    x[:4, 3] = [1.0, 2.0, 4.0, 8.0]  # missing rows are ignored, not zeros
    ci = stats.bootstrap_mean_ci(x, n_resamples=300, rng=0)
    assert list(ci.n) == [6, 1, 0, 4]
    assert (ci.low[0], ci.mean[0], ci.high[0]) == (3.5, 3.5, 3.5) and ci.method[0] == "constant"
    assert ci.mean[1] == 7.0 and np.isnan(ci.low[1]) and np.isnan(ci.high[1])
    assert ci.method[1] == "none" and np.isnan(ci.mean[2])
    assert ci.mean[3] == pytest.approx(3.75) and ci.low[3] < 3.75 < ci.high[3]
    alone = stats.bootstrap_mean_ci([1.0, 2.0, 4.0, 8.0], n_resamples=300, rng=0)
    assert (ci.low[3], ci.high[3]) == (alone.low[0], alone.high[0])


def test_ci_falls_back_to_percentile_where_bca_is_nan(monkeypatch):
    real = stats._bootstrap
    calls = []

    def bca_fails_on_first_column(sub, how, n_resamples, confidence, rng):
        lo, hi = real(sub, how, n_resamples, confidence, rng)
        calls.append((how, sub.shape[1]))
        if how == "BCa":
            lo[0] = np.nan
        return lo, hi

    monkeypatch.setattr(stats, "_bootstrap", bca_fails_on_first_column)
    x = np.random.default_rng(1).normal(size=(10, 3))
    ci = stats.bootstrap_mean_ci(x, n_resamples=400, rng=0)
    assert list(ci.method) == ["percentile", "BCa", "BCa"]
    assert calls == [("BCa", 3), ("percentile", 1)]
    assert np.isfinite(ci.low).all() and np.all(ci.low < ci.high)


def test_bootstrap_is_reproducible_from_the_seed():
    x = np.random.default_rng(3).normal(size=(8, 5))
    a = stats.bootstrap_mean_ci(x, n_resamples=300, rng=stats.rng_for(0, "g"))
    b = stats.bootstrap_mean_ci(x, n_resamples=300, rng=stats.rng_for(0, "g"))
    c = stats.bootstrap_mean_ci(x, n_resamples=300, rng=stats.rng_for(1, "g"))
    np.testing.assert_array_equal(a.low, b.low)
    assert not np.array_equal(a.low, c.low)


# --------------------------------------------------------------------------- tests and effect size


@pytest.mark.parametrize(
    "n_a,n_b,ties", [(5, 7, False), (20, 20, False), (20, 20, True), (3, 30, True)]
)
def test_mann_whitney_equals_scipy(n_a, n_b, ties):
    rng = np.random.default_rng(n_a * 100 + n_b)
    a, b = rng.normal(0.5, 1, n_a), rng.normal(0, 1, n_b)
    if ties:
        a, b = np.round(a), np.round(b)
    ref = sps.mannwhitneyu(a, b, alternative="two-sided")
    assert stats.mann_whitney(a, b) == (ref.statistic, ref.pvalue)
    assert np.isnan(stats.mann_whitney(a, [])[1])


def test_bonferroni_multiplies_by_family_size_and_caps_at_one():
    np.testing.assert_array_equal(stats.bonferroni([0.01, 0.02, 0.5]), [0.03, 0.06, 1.0])
    np.testing.assert_array_equal(stats.bonferroni([0.4], m=3), [1.0])
    np.testing.assert_allclose(stats.bonferroni([0.004, 0.3], m=2), [0.008, 0.6])
    assert stats.bonferroni([0.9999, 1.0], m=5).max() == 1.0


@pytest.mark.parametrize(
    "a,b,expected",
    [
        ([1, 2, 3], [1, 2, 3], 0.5),
        ([4, 5], [1, 2], 1.0),
        ([1, 2], [4, 5], 0.0),
        ([1, 2, 3], [2], 0.5),  # (0 + 0.5 + 1) / 3
        ([2, 3], [1, 2], 0.875),  # (1 + 0.5 + 1 + 1) / 4
        ([1, 1, 1], [1], 0.5),
        ([3], [1, 2, 3, 4], 0.625),  # (1 + 1 + 0.5 + 0) / 4
    ],
)
def test_a12_hand_computed(a, b, expected):
    assert stats.a12(a, b) == pytest.approx(expected)


def test_a12_is_u_over_mn():
    rng = np.random.default_rng(5)
    a, b = np.round(rng.normal(1, 1, 13)), np.round(rng.normal(0, 1, 9))
    u, _ = stats.mann_whitney(a, b)
    assert stats.a12(a, b) == pytest.approx(u / (13 * 9))


def _final_frame(groups: dict[tuple[str, str], list[float]]) -> pd.DataFrame:
    rows = [
        {"run_id": i, "robot": r, "condition": c, "seed": i, "measure": "final_best_post_eval",
         "value": v}
        for (r, c), vals in groups.items()
        for i, v in enumerate(vals)
    ]
    return pd.DataFrame(rows)


def test_comparison_families_follow_the_paper():
    rng = np.random.default_rng(0)
    groups = {
        ("walker", "fixed"): rng.normal(0, 1, 6).tolist(),
        ("walker", "coevolving"): rng.normal(2, 1, 6).tolist(),
        ("walker", "pre_evolved"): rng.normal(0.5, 1, 5).tolist(),
        ("cheetah", "fixed"): rng.normal(0, 1, 4).tolist(),
        ("cheetah", "coevolving"): rng.normal(1, 1, 4).tolist(),  # no pre_evolved: 1 comparison
        ("chain7", "coevolving"): rng.normal(1, 1, 5).tolist(),
        ("chain7", "pre_evolved"): rng.normal(0, 1, 5).tolist(),
        ("chain7", "fixed"): rng.normal(0, 1, 5).tolist(),  # not a comparison of the paper
    }
    c = stats.compare_groups(_final_frame(groups))
    made = {(r, a, b): m for r, a, b, m in c[["robot", "a", "b", "family_size"]].itertuples(
        index=False)}
    assert made == {
        ("walker", "coevolving", "fixed"): 3,
        ("walker", "coevolving", "pre_evolved"): 3,
        ("walker", "pre_evolved", "fixed"): 3,
        ("cheetah", "coevolving", "fixed"): 1,
        ("chain7", "coevolving", "pre_evolved"): 1,
    }
    assert list(c["robot"].unique()) == ["walker", "cheetah", "chain7"]
    for row in c.itertuples():
        a, b = groups[(row.robot, row.a)], groups[(row.robot, row.b)]
        ref = sps.mannwhitneyu(a, b, alternative="two-sided")
        assert (row.U, row.p) == (ref.statistic, ref.pvalue)
        assert row.p_bonferroni == min(1.0, ref.pvalue * row.family_size)
        assert stats.a12(a, b) == row.A12
        assert (row.n_a, row.n_b) == (len(a), len(b))


def test_unknown_robot_compares_all_pairs():
    assert stats.comparisons_for("hexapod", ["pre_evolved", "fixed", "coevolving"]) == [
        ("coevolving", "fixed"), ("pre_evolved", "fixed"), ("pre_evolved", "coevolving")]


# --------------------------------------------------------------------------- step grid


def test_make_grid():
    g = grid.make_grid(1e8, 100)
    assert len(g) == 100 and g[0] == 1e6 and g[-1] == 1e8
    np.testing.assert_allclose(grid.make_grid(1e6, step=1e5), np.arange(1, 11) * 1e5)
    with pytest.raises(ValueError):
        grid.make_grid(0, 10)


def test_carry_forward_hand_case():
    steps, values = [10, 20, 35], [1.0, 2.0, 5.0]
    out = grid.carry_forward(steps, values, [5, 10, 15, 20, 34, 35, 36, 100])
    np.testing.assert_array_equal(out, [np.nan, 1, 1, 2, 2, 5, np.nan, np.nan])


def test_grid_never_extrapolates_or_invents():
    rng = np.random.default_rng(0)
    g = grid.make_grid(1000.0, 50)
    for _ in range(200):
        n = rng.integers(1, 40)
        steps = np.sort(rng.choice(np.arange(1, 1200), size=n, replace=False)).astype(float)
        values = np.maximum.accumulate(rng.normal(size=n))
        out = grid.carry_forward(steps, values, g)
        ok = ~np.isnan(out)
        assert not np.any(ok & (g > steps[-1])), "value past the run's last step"
        assert not np.any(ok & (g < steps[0])), "value before the run's first step"
        assert np.all(ok[(g >= steps[0]) & (g <= steps[-1])])
        for gi, v in zip(g[ok], out[ok], strict=True):
            assert v == values[np.flatnonzero(steps <= gi)[-1]]
        assert set(out[ok]) <= set(values)


def test_bin_mean_hand_case():
    g = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    out = grid.bin_mean([5, 10, 12, 18, 35, 41], [1.0, 3.0, 4.0, 6.0, 9.0, 1.0], g)
    # (0,10]: 1,3 ; (10,20]: 4,6 ; (20,30]: empty inside the span → last before (6) ;
    # (30,40]: 9 ; 50 is past the last record (41) → missing
    np.testing.assert_array_equal(out, [2.0, 5.0, 6.0, 9.0, np.nan])


def test_curves_of_runs_of_different_length(tmp_path):
    write_run(tmp_path / "a", robot="walker", condition="fixed", seed=0,
              steps=[100, 200, 300, 400, 500, 600, 700, 800, 900, 1000],
              post_eval=[1, 2, 3, 4, 5, 6, 7, 8, 9, 10], budget_steps=1000)
    write_run(tmp_path / "b", robot="walker", condition="fixed", seed=1, status="running",
              steps=[150, 300, 450], post_eval=[10, 5, 20], budget_steps=1000)
    data = load.load([tmp_path])
    ctx = compute(data, Options(include_unfinished=True, resamples=100, curve_resamples=100,
                                grid_points=10))
    c = ctx.curves.set_index("steps")
    assert list(ctx.grids["walker"]) == [100.0 * i for i in range(1, 11)]
    assert list(c["n"]) == [1, 2, 2, 2, 1, 1, 1, 1, 1, 1]
    # run b's best: 10 from step 150 (grid 200, 300, 400), 20 from step 450, which no grid point
    # at or before its last step (450) sees, so 20 never appears and grid 500 is missing
    assert c.loc[200, "mean"] == (2 + 10) / 2 and c.loc[400, "mean"] == (4 + 10) / 2
    assert c.loc[500, "mean"] == 5 and c.loc[1000, "mean"] == 10
    assert np.isnan(c.loc[100, "ci_low"])  # one run: no CI


# --------------------------------------------------------------------------- loading


@pytest.fixture
def mixed_sweep(tmp_path):
    root = tmp_path / "sweep"
    write_sweep(root, robots=["walker"], conditions=["fixed", "coevolving"], seeds=range(3),
                n_generations=30, budget_steps=300_000)
    write_run(root / "walker" / "fixed" / "seed_3", robot="walker", condition="fixed", seed=3,
              n_generations=30, budget_steps=300_000, status="failed",
              error="ValueError: NaN in observation", fraction_done=0.4)
    write_run(root / "walker" / "fixed" / "seed_4", robot="walker", condition="fixed", seed=4,
              n_generations=30, budget_steps=300_000, status="running", fraction_done=0.5)
    write_run(root / "walker" / "coevolving" / "seed_5", robot="walker", condition="coevolving",
              seed=5, n_generations=30, budget_steps=300_000, status="finished",
              write_final=False)
    return root


def test_load_statuses_config_columns_and_tidy_frame(mixed_sweep):
    data = load.load([mixed_sweep])
    runs = data.runs.set_index(["condition", "seed"])
    assert len(data.runs) == 9  # multirun.yaml and .hydra are not runs
    assert runs.loc[("fixed", 3), "status"] == "failed"
    assert runs.loc[("fixed", 3), "error"] == "ValueError: NaN in observation"
    assert runs.loc[("fixed", 4), "status"] == "unfinished"
    assert runs.loc[("coevolving", 5), "status"] == "unfinished"
    assert "final.json is missing" in runs.loc[("coevolving", 5), "reason"]
    assert (runs.loc[("fixed", 0), ["status", "n_generations"]] == ["finished", 30]).all()
    g = data.generations
    for col in ["robot", "condition", "seed", "generation", "steps", "post_eval",
                "best_post_eval", "es.sigma", "budget.steps", "condition.name"]:
        assert col in g.columns, col
    assert len(g) == 30 * 7 + 12 + 15
    assert (g["es.sigma"] == 0.02).all() and set(g["robot"]) == {"walker"}
    assert np.isfinite(data.runs["final_retest"]).sum() == 6
    one = g[g["run_id"] == runs.loc[("fixed", 0), "run_id"]]
    assert one["steps"].is_monotonic_increasing and len(one) == 30


def test_failed_run_excluded_by_default_and_included_with_flag(mixed_sweep):
    data = load.load([mixed_sweep])
    default = compute(data, FAST)
    assert set(default.selection.excluded["seed"]) == {3, 4, 5}
    row = default.comparisons.query("measure == 'final_best_post_eval'").iloc[0]
    assert (row.a, row.b, row.n_a, row.n_b) == ("coevolving", "fixed", 3, 3)
    assert default.curves.query("condition == 'fixed'")["n"].max() == 3

    flagged = compute(data, Options(**{**FAST.__dict__, "include_unfinished": True}))
    assert flagged.selection.excluded.empty
    row = flagged.comparisons.query("measure == 'final_best_post_eval'").iloc[0]
    assert (row.n_a, row.n_b) == (4, 5)
    retest = flagged.comparisons.query("measure == 'final_retest'").iloc[0]
    assert (retest.n_a, retest.n_b) == (3, 3)  # only runs with final.json have a re-test
    fixed = flagged.curves.query("condition == 'fixed'").sort_values("steps")
    assert fixed["n"].max() == 5 and fixed["n"].iloc[-1] == 3  # the two stopped runs drop out


def test_a_cut_last_line_is_not_yet_a_row(tmp_path):
    run = write_run(tmp_path / "r", steps=[10, 20, 30], post_eval=[1, 2, 3], budget_steps=30)
    text = (run / "generations.csv").read_text()
    (run / "generations.csv").write_text(text + "4,4")  # a run killed while appending
    data = load.load([tmp_path])
    g = data.generations
    assert list(g["generation"]) == [1, 2, 3] and list(g["steps"]) == [10, 20, 30]
    assert data.problems == []


def test_a_repeated_generation_is_reported_not_dropped(tmp_path):
    """A resumed run truncates its rows back to its checkpoint, so a repeated generation is
    damage: said, and the run left out (it used to be deduplicated silently)."""
    run = write_run(tmp_path / "r", steps=[10, 20, 30], post_eval=[1, 2, 3], budget_steps=30)
    text = (run / "generations.csv").read_text().splitlines()
    (run / "generations.csv").write_text("\n".join([*text, text[2]]) + "\n")
    data = load.load([tmp_path])
    [problem] = data.problems
    assert "generations.csv: line 5: generation 2 is not the row's number" in problem
    assert load.select(data).included.empty


def test_duplicate_seeds_mixed_versions_and_dirty_are_warned(tmp_path):
    write_sweep(tmp_path / "a", robots=["walker"], conditions=["fixed"], seeds=[0, 1],
                n_generations=10)
    write_sweep(tmp_path / "b", robots=["walker"], conditions=["fixed"], seeds=[1],
                n_generations=10, commit="feedface", dirty=True)
    data = load.load([tmp_path / "a", tmp_path / "b", tmp_path / "a" / "walker"])
    assert len(data.runs) == 3  # the run reached twice is counted once
    w = load.select(data).warnings
    assert any("seed 1 appears in 2 runs" in x for x in w)
    assert any("2 code versions" in x for x in w)
    assert any("1 of 3 runs were made from a dirty work tree" in x for x in w)
    clean = load.select(load.load([tmp_path / "a"])).warnings
    assert clean == []


def test_runs_that_share_seeds_across_conditions_are_warned(tmp_path):
    write_sweep(tmp_path, robots=["walker"], conditions=["fixed", "coevolving"], seeds=[0, 1],
                n_generations=5, config_extra={"seeding": "paired"})
    [w] = load.select(load.load([tmp_path])).warnings
    assert w.startswith("walker: 4 runs share their seeds' random draws across conditions")


def test_identity_falls_back_to_provenance_and_missing_dir_is_an_error(tmp_path):
    run = write_run(tmp_path / "x" / "seed_7", robot="cheetah", condition="fixed", seed=7,
                    n_generations=5)
    (run / ".hydra" / "config.yaml").unlink()
    r = load.load([tmp_path]).runs.iloc[0]
    assert (r["robot"], r["condition"], r["seed"], r["status"]) == ("cheetah", "fixed", 7,
                                                                      "finished")
    with pytest.raises(FileNotFoundError):
        load.load([tmp_path / "nope"])


def test_one_directory_is_taken_as_a_str_or_a_path(mixed_sweep):
    """load("results/study") used to walk the string's characters ("t does not exist")."""
    from coevolve import provenance, status

    runs = load.load([mixed_sweep]).runs
    for one in (str(mixed_sweep), mixed_sweep):
        assert load.load(one).runs["path"].tolist() == runs["path"].tolist()
        assert len(load.find_run_dirs(one)) == len(runs) == len(status.collect(one))
        assert len(provenance.review(one)[0]) == len(runs)
    with pytest.raises(FileNotFoundError, match="nope does not exist"):
        load.load(str(mixed_sweep / "nope"))


# --------------------------------------------------------------------------- figures and report


@pytest.fixture(scope="module")
def full_analysis(tmp_path_factory):
    """All four robots with the paper's conditions (5 seeds; 4 for the chains), one failed run."""
    tmp = tmp_path_factory.mktemp("full")
    sweep = tmp / "sweep"
    write_sweep(sweep, robots=["walker", "cheetah"], conditions=["fixed", "coevolving",
                "pre_evolved"], seeds=range(5), n_generations=40, budget_steps=2_000_000,
                spread=30.0)
    write_sweep(sweep / "chains", robots=["chain7", "chain13"],
                conditions=["coevolving", "pre_evolved"], seeds=range(4), n_generations=40,
                budget_steps=4_000_000, spread=30.0, seed=1)
    write_run(sweep / "chains" / "chain13" / "pre_evolved" / "seed_9", robot="chain13",
              condition="pre_evolved", seed=9, status="failed", error="OSError: disk full",
              n_generations=40, budget_steps=4_000_000, fraction_done=0.3)
    out = tmp / "out"
    captured: dict[str, object] = {}
    legends: dict[str, list[tuple[str, list[str]]]] = {}
    overlaps: dict[str, list[str]] = {}
    real_save = figmod.save_figure

    def capture(fig, out_dir, key, **kwargs):
        captured[key] = [
            (ax, [(line.get_label(), line.get_color()) for line in ax.get_lines()])
            for ax in fig.axes
        ]
        legends[key] = [(ax.get_title(), [t.get_text() for t in ax.get_legend().get_texts()])
                        for ax in fig.axes if ax.get_legend() is not None]
        overlaps[key] = legend_overlaps(fig)
        return real_save(fig, out_dir, key, **kwargs)

    figmod.save_figure = capture
    try:
        code = main([str(sweep), "--out", str(out), "--resamples", "400",
                     "--curve-resamples", "200", "--grid-points", "25", "--seed", "3"])
    finally:
        figmod.save_figure = real_save
    assert code == 0
    captured["legends"] = legends
    captured["overlaps"] = overlaps
    return out, captured


def legend_overlaps(fig) -> list[str]:
    """Where a legend's box (display coordinates, the figure laid out) holds a point of a
    plotted line or CI band: every vertex, and 20 points along every segment between two."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [ax.get_legend().get_window_extent(renderer) for ax in fig.axes
             if ax.get_legend() is not None] + [leg.get_window_extent(renderer)
                                                for leg in fig.legends]
    hits = []
    for ax in fig.axes:
        shapes = [(line.get_label(), line.get_transform().transform(line.get_xydata()))
                  for line in ax.get_lines()]
        shapes += [(f"band {i}", coll.get_transform().transform(path.vertices))
                   for i, coll in enumerate(ax.collections) for path in coll.get_paths()]
        for name, pts in shapes:
            pts = pts[np.isfinite(pts).all(axis=1)]
            if len(pts) > 1:
                t = np.linspace(0, 1, 20)[:, None, None]
                pts = (pts[:-1] + t * (pts[1:] - pts[:-1])).reshape(-1, 2)
            for box in boxes:
                inside = ((pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1)
                          & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1))
                if inside.any():
                    hits.append(f"{ax.get_title()!r}: {name}")
    return hits


def test_cli_writes_figures_tables_and_report(full_analysis):
    out, _ = full_analysis
    for key in ["figure2", "figure3", "figure4", "figure6"]:
        for ext in ["png", "pdf"]:
            assert (out / f"{key}.{ext}").stat().st_size > 1000
    for name in ["stats.csv", "stats.md", "groups.csv", "curves.csv", "runs.csv", "report.md"]:
        assert (out / name).exists(), name
    report = (out / "report.md").read_text()
    for key in ["figure2", "figure3", "figure4", "figure6"]:
        assert f"]({key}.png)" in report
    # synthetic runs have no best.npz, so only the body panels (Figures 5 and 7) may be missing
    assert not re.search(r"\*\*Figure [2346]:.*\*\* is not produced", report)
    assert "OSError: disk full" in report  # the failed run and its error are reported
    assert "90 % bootstrapped CI" in report and "200 resamples per grid point" in report


def test_report_sentences_match_the_statistics_table(full_analysis):
    out, _ = full_analysis
    table = pd.read_csv(out / "stats.csv")
    report = (out / "report.md").read_text()
    assert len(table) == 2 * (3 + 3 + 1 + 1)  # two measures × the paper's comparisons
    assert set(table["resamples"]) == {400} and set(table["bootstrap_seed"]) == {3}
    row = table.query("robot == 'walker' and a == 'coevolving' and b == 'fixed' "
                      "and measure == 'final_best_post_eval'").iloc[0]
    # levels 1600 vs 1000 with spread 30: every co-evolving run beats every fixed one
    assert row["A12"] == 1.0 and row["U"] == 25 and row["family_size"] == 3
    assert row["p"] == pytest.approx(2 / 252)  # exact: 2 of the C(10, 5) orderings are as extreme
    assert row["p_bonferroni"] == pytest.approx(min(1, 3 * row["p"]))
    m = re.search(r"co-evolving > fixed on walker: U = 25, p = ([0-9.e-]+), "
                  r"Bonferroni-corrected p = ([0-9.e-]+) \(× 3; significant at α = 0.05\), "
                  r"A12 = 1.00, n = 5 \+ 5\.", report)
    assert m, "no sentence for co-evolving vs fixed on walker"
    assert float(m.group(1)) == pytest.approx(row["p"], abs=5e-4)
    assert float(m.group(2)) == pytest.approx(row["p_bonferroni"], abs=5e-4)
    # a chain is a family of one comparison: p is not multiplied (4 + 4 runs, exact p = 2/70)
    assert "co-evolving > pre-evolved on chain7: U = 16, p = 0.029, Bonferroni-corrected p = " \
        "0.029 (× 1; significant at α = 0.05)" in report
    chain13 = table.query("robot == 'chain13'")
    assert set(chain13["n_b"]) == {4} and set(chain13["family_size"]) == {1}
    assert report.count("Bonferroni-corrected p =") == len(table)


def test_one_colour_per_condition_and_si_step_axis(full_analysis):
    _, captured = full_analysis
    seen: dict[str, set] = {}
    for key in ("figure2", "figure3", "figure4", "figure6"):
        for _ax, lines in captured[key]:
            for lab, color in lines:
                if not lab.startswith("_"):
                    condition = lab.split(" (n = ")[0]
                    seen.setdefault(condition, set()).add(tuple(np.round(color, 6)))
    assert set(seen) == {"fixed", "co-evolving", "pre-evolved"}
    assert all(len(colors) == 1 for colors in seen.values()), seen
    assert len({c for colors in seen.values() for c in colors}) == 3
    ax = captured["figure2"][0][0]
    assert ax.xaxis.get_major_formatter()(4e7) == "40M"
    assert ax.get_ylabel() == "best post-evaluation"
    assert len(captured["figure2"]) == 2 and len(captured["figure3"]) == 8  # 4 robots × 2 rows
    # per-seed figures: each run in its condition's colour (the grey line is the mean)
    for (robot, condition), n in {("walker", "pre_evolved"): 5, ("chain13", "pre_evolved"): 4,
                                  ("chain7", "coevolving"): 4}.items():
        panels = captured[f"runs_{robot}_{condition}"]
        assert len(panels) == n
        for _ax, lines in panels:
            assert [c for _, c in lines][1] == figmod.condition_color(condition)


def test_every_panel_legend_gives_n_per_group(full_analysis):
    """5 seeds per walker/cheetah group, 4 per chain group (the failed chain13 run excluded)."""
    legends = full_analysis[1]["legends"]
    assert legends["figure2"] == [("Walker2D", ["fixed (n = 5)", "co-evolving (n = 5)"]),
                                  ("HalfCheetah", ["fixed (n = 5)", "co-evolving (n = 5)"])]
    assert legends["figure4"][1] == ("HalfCheetah", ["fixed (n = 5)", "co-evolving (n = 5)",
                                                     "pre-evolved (n = 5)"])
    assert legends["figure6"] == [
        ("7-element chain", ["co-evolving (n = 4)", "pre-evolved (n = 4)"]),
        ("13-element chain", ["co-evolving (n = 4)", "pre-evolved (n = 4)"])]
    body_row = [texts for title, texts in legends["figure3"] if title == ""]
    assert body_row == [["co-evolving (n = 5)"]] * 2 + [["co-evolving (n = 4)"]] * 2  # bodies


def test_no_legend_covers_data(full_analysis):
    """Every legend of every figure sits off the plotted lines and bands (Figure 4's used to
    sit on its curves)."""
    overlaps = full_analysis[1]["overlaps"]
    assert {"figure2", "figure3", "figure4", "figure6", "seeds"} <= set(overlaps)
    assert {k: v for k, v in overlaps.items() if v} == {}


def test_the_legend_check_sees_a_legend_on_the_data():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], label="diagonal")
    ax.plot([0, 1], [0.9, 0.9], label="top")
    ax.legend(loc="center")
    assert legend_overlaps(fig) == ["'': diagonal"]
    plt.close(fig)


def test_legend_says_where_runs_end_early():
    frame = pd.DataFrame({"robot": "walker", "condition": "fixed", "steps": [1, 2, 3],
                          "n": [3, 3, 2]})
    assert figmod.legend_text(frame, "walker", "fixed") == "fixed (n = 3, 2 at the end)"
    assert figmod.legend_text(frame.iloc[:2], "walker", "fixed") == "fixed (n = 3)"


def test_report_says_which_figures_are_missing_and_why(tmp_path):
    sweep = tmp_path / "sweep"
    write_sweep(sweep, robots=["walker"], conditions=["fixed", "coevolving"], seeds=range(3),
                n_generations=20, write_variation=False)
    for s in range(2):
        write_run(sweep / "walker" / "pre_evolved" / f"seed_{s}", robot="walker",
                  condition="pre_evolved", seed=s, status="failed", n_generations=20)
    ctx, results, report = analyse([sweep], tmp_path / "out", FAST)
    by_key = {r.key: r for r in results}
    assert by_key["figure2"].paths and by_key["figure4"].paths
    assert by_key["figure6"].missing == "no runs of a robot whose bauplan evolves (the chains)"
    assert by_key["figure3"].missing and "variation.csv" in by_key["figure3"].missing
    assert not (tmp_path / "out" / "figure6.png").exists()
    text = report.read_text()
    assert "Missing figures:" in text
    assert re.search(r"\*\*Figure 6: .*\*\* is not produced: no runs of a robot whose bauplan "
                     r"evolves \(the chains\)", text)
    assert re.search(r"\*\*Figure 3: .*\*\* is not produced: no variation.csv data", text)
    assert "cheetah" not in text  # a robot nobody ran is simply absent
    assert "walker pre-evolved: 2 runs found (2 failed), none included" in text


def test_extra_figure_generators_can_register(tmp_path, monkeypatch):
    write_sweep(tmp_path / "s", robots=["walker"], conditions=["coevolving"], seeds=range(2),
                n_generations=10)
    calls = []

    def body_panels(ctx, out):
        calls.append(len(ctx.selection.included))
        path = out / "figure5.png"
        path.write_bytes(b"\x89PNG fake")
        return FigureResult(key="figure5", title="Figure 5: bodies", caption="Bodies.",
                            paths=[path])

    def not_yet(ctx, out):
        return FigureResult(key="figure7", title="Figure 7: chains", missing="not implemented")

    def broken(ctx, out):
        raise RuntimeError("boom")

    monkeypatch.setattr(figmod, "FIGURES", list(figmod.FIGURES))
    for fn in (body_panels, not_yet, broken):
        figmod.register_figure(fn)
    _, results, report = analyse([tmp_path / "s"], tmp_path / "out", FAST)
    text = report.read_text()
    assert calls == [2]
    assert "![Figure 5: bodies](figure5.png)" in text and "*Bodies.*" in text
    assert "**Figure 7: chains** is not produced: not implemented" in text
    assert "generator failed: RuntimeError('boom')" in text
    assert [r.key for r in results][-3:] == ["figure5", "figure7", "broken"]


def test_python_m_analysis_entry_point(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "analysis", str(tmp_path / "missing"), "--out",
                          str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2 and "does not exist" in bad.stderr
    write_run(tmp_path / "one", n_generations=5)
    ok = subprocess.run([sys.executable, "-m", "analysis", str(tmp_path / "one"), "--out",
                         str(tmp_path / "o"), "--resamples", "100", "--curve-resamples", "100"],
                        cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "1 runs found, 1 used" in ok.stdout
    assert (tmp_path / "o" / "report.md").exists()
    runs = pd.read_csv(tmp_path / "o" / "runs.csv")
    assert runs.loc[0, "status"] == "finished"
    assert json.loads((tmp_path / "one" / "final.json").read_text())["episodes"] == 10


# ------------------------------------------------------------------------------- ablation
def test_ablation_pools_conditions_and_tests_each_level_pair_like_scipy(tmp_path):
    from scipy.stats import mannwhitneyu

    from analysis import ablation

    for level, shift in (("l1", 0.0), ("l2", 300.0)):
        write_sweep(tmp_path / level, robots=["walker"], conditions=["fixed", "coevolving"],
                    seeds=range(5), levels={"fixed": 1000 + shift, "coevolving": 900 + shift},
                    seed=len(level) + int(shift), n_generations=8,
                    config_extra={"es.decay": level})
    out = tmp_path / "out"
    assert ablation.main([str(tmp_path / "l1"), str(tmp_path / "l2"), "--key", "es.decay",
                          "--out", str(out), "--resamples", "200"]) == 0
    tests = pd.read_csv(out / "ablation_tests.csv")
    runs = load.select(load.load([tmp_path])).included
    for scope in ("pooled", "fixed", "coevolving"):
        row = tests[(tests["scope"] == scope) & (tests["measure"] == "final_best_post_eval")]
        [row] = row.to_dict("records")
        sel = runs if scope == "pooled" else runs[runs["condition"] == scope]
        a = sel[sel["es.decay"] == "l2"]["final_best_post_eval"]
        b = sel[sel["es.decay"] == "l1"]["final_best_post_eval"]
        expected = mannwhitneyu(a, b, alternative="two-sided")
        assert (row["a"], row["b"], row["n_a"], row["n_b"]) == ("l2", "l1", len(a), len(b))
        assert row["U"] == expected.statistic and row["p"] == pytest.approx(expected.pvalue)
    assert (tests["A12"] > 0.5).all()  # l2 was written 300 higher
    groups = pd.read_csv(out / "ablation_groups.csv")
    assert set(groups["scope"]) == {"pooled", "fixed", "coevolving"}
    assert groups[groups["scope"] == "pooled"]["n"].eq(10).all()
    assert "es.decay" in (out / "ablation.md").read_text()


def test_ablation_with_one_level_says_there_is_nothing_to_compare(tmp_path, capsys):
    from analysis import ablation

    write_sweep(tmp_path, robots=["walker"], conditions=["fixed"], seeds=[0, 1],
                n_generations=5, config_extra={"es.decay": "l1"})
    assert ablation.main([str(tmp_path), "--key", "es.decay", "--out", str(tmp_path / "o")]) == 2
    assert "only 1 value(s) of es.decay" in capsys.readouterr().err


# ------------------------------------------------------------------------------- claims
def test_noether_seeds_needed_by_hand():
    from analysis.stats import seeds_needed

    # (1.959964 + 0.841621)^2 / (6 * 0.2^2) = 32.70
    assert seeds_needed(0.7, 0.05) == 33
    assert seeds_needed(0.3, 0.05) == 33  # the direction does not matter
    assert seeds_needed(0.5, 0.05) == float("inf")


def _claims(tmp_path, levels, seeds):
    from analysis.claims import claims_table

    write_sweep(tmp_path, robots=["walker"], conditions=["fixed", "coevolving", "pre_evolved"],
                seeds=seeds, levels=levels, n_generations=30, spread=20.0)
    ctx = compute(load.load([tmp_path]), Options(resamples=500, curve_resamples=50))
    return claims_table(ctx).set_index("claim")


def test_claims_supported_contradicted_or_not_significant(tmp_path):
    t = _claims(tmp_path / "a", {"fixed": 1000, "coevolving": 2000, "pre_evolved": 1000},
                range(10))
    assert t.loc["walker: co-evolving beats fixed", "verdict"] == "supported"
    assert t.loc["walker: co-evolving beats pre-evolved", "verdict"] == "supported"
    assert t.loc["walker: pre-evolved does not differ from fixed", "verdict"] == "supported"
    rate = t.loc["walker: body parameters of co-evolving runs keep changing at an almost "
                 "constant rate"]
    assert rate["verdict"] == "supported" and "10 of 10 runs still changing" in rate["observed"]

    t = _claims(tmp_path / "b", {"fixed": 2000, "coevolving": 1000, "pre_evolved": 3000},
                range(10))
    assert t.loc["walker: co-evolving beats fixed", "verdict"] == "contradicted"
    assert t.loc["walker: pre-evolved does not differ from fixed", "verdict"] == "contradicted"

    t = _claims(tmp_path / "c", {"fixed": 1000, "coevolving": 1010, "pre_evolved": 1000},
                range(3))
    row = t.loc["walker: co-evolving beats fixed"]
    assert row["verdict"] == "not significant at this scale" and row["seeds_needed"] > 3


def test_a_run_without_change_in_the_middle_third_is_counted_not_dropped(tmp_path):
    """Its ratio last/middle is undefined; the claim says so instead of silently using n - 1."""
    write_sweep(tmp_path, robots=["walker"], conditions=["coevolving"], seeds=range(4),
                n_generations=30)
    run = tmp_path / "walker" / "coevolving" / "seed_0"
    var = pd.read_csv(run / "variation.csv")
    budget = float(load.load([run]).runs["budget_steps"].iloc[0])
    middle = (var["steps"] > budget / 3) & (var["steps"] <= 2 * budget / 3)
    assert middle.any()
    var.loc[middle, ["control_variation", "body_variation"]] = 0.0
    var.to_csv(run / "variation.csv", index=False)
    from analysis.claims import claims_table

    ctx = compute(load.load([tmp_path]), Options(resamples=500, curve_resamples=50))
    observed = claims_table(ctx).set_index("claim").loc[
        "walker: body parameters of co-evolving runs keep changing at an almost constant rate",
        "observed"]
    assert "3 of 3 runs still changing; 1 left out: no change in the middle third" in observed
    # no run with a ratio: the claim is still there, saying why it cannot be tested
    for seed in range(1, 4):
        path = tmp_path / "walker" / "coevolving" / f"seed_{seed}" / "variation.csv"
        var = pd.read_csv(path)
        var.loc[middle, ["control_variation", "body_variation"]] = 0.0
        var.to_csv(path, index=False)
    ctx = compute(load.load([tmp_path]), Options(resamples=500, curve_resamples=50))
    row = claims_table(ctx).set_index("claim").loc[
        "walker: body parameters of co-evolving runs keep changing at an almost constant rate"]
    assert row["verdict"] == "not significant at this scale"
    assert "undefined in all 4 runs (no change in the middle third" in row["observed"]


# ------------------------------------------------------- issue 9: what analysis must not hide
def test_a_malformed_generations_row_is_reported_never_shifted(tmp_path):
    """An extra field in the first data row used to become pandas' index, shifting every column
    (`steps` held fitness); a non-numeric cell or a NaN row was dropped. Each is now said, with
    its file and line, and the run left out."""
    cases = {
        "extra field": lambda lines: [lines[0], lines[1] + ",9.5", *lines[2:]],
        "non-numeric": lambda lines: [*lines[:2], ",".join([lines[2].split(",")[0], "abc",
                                                             *lines[2].split(",")[2:]]),
                                      *lines[3:]],
        "nan row": lambda lines: [lines[0], lines[1], ",".join(["nan"] * 9), *lines[2:]],
    }
    expected = {"extra field": "line 2 has 10 fields, its header 9",
                "non-numeric": "line 3: steps is 'abc', not a finite number",
                "nan row": "line 3: generation is 'nan', not a finite number"}
    for name, damage in cases.items():
        run = write_run(tmp_path / name.replace(" ", "_"), n_generations=5)
        path = run / "generations.csv"
        path.write_text("\n".join(damage(path.read_text().splitlines())) + "\n")
    data = load.load([tmp_path])
    assert len(data.problems) == 3
    for name, text in expected.items():
        [problem] = [p for p in data.problems if name.replace(" ", "_") in p]
        assert f"generations.csv: {text}" in problem, problem
    sel = load.select(data)
    assert sel.included.empty and len(sel.excluded) == 3
    assert data.generations.empty  # nothing shifted into the curves


def test_non_finite_final_json_is_left_out_with_a_warning_naming_the_run(tmp_path):
    paths = write_sweep(tmp_path, robots=["walker"], seeds=range(4))
    for path, value in ((paths[0], float("nan")), (paths[1], float("inf"))):
        final = json.loads((path / "final.json").read_text())
        (path / "final.json").write_text(json.dumps(final | {"mean": value}))
    ctx = compute(load.load([tmp_path]), FAST)
    problems = ctx.data.problems
    assert any(f"{paths[0]}/final.json: mean is nan, not a finite number" in p for p in problems)
    assert any(f"{paths[1]}/final.json: mean is inf, not a finite number" in p for p in problems)
    assert set(ctx.selection.excluded["path"]) == {str(paths[0]), str(paths[1])}
    assert np.isfinite(ctx.groups[["mean", "ci_low", "ci_high"]].to_numpy()).all()


def test_config_provenance_and_directory_that_disagree_are_left_out(tmp_path):
    write_sweep(tmp_path, robots=["walker", "cheetah"], conditions=["fixed"], seeds=range(2))
    walker = tmp_path / "walker" / "fixed" / "seed_1"
    shutil.rmtree(tmp_path / "cheetah" / "fixed" / "seed_1")
    shutil.copytree(walker, tmp_path / "cheetah" / "fixed" / "seed_1")  # a walker run, misfiled
    data = load.load([tmp_path])
    [problem] = data.problems
    assert "cheetah/fixed/seed_1: robot walker in .hydra/config.yaml and provenance.json, " \
           "cheetah in its directory name" in problem
    sel = load.select(data)
    assert len(sel.included) == 3 and (sel.included["robot"] == "walker").sum() == 2


def test_a_damaged_hydra_config_is_said_and_the_run_left_out(tmp_path):
    run = write_run(tmp_path / "walker" / "fixed" / "seed_0", condition="fixed")
    (run / ".hydra" / "config.yaml").write_text("robot: {name: walker\n")
    data = load.load([tmp_path])
    [problem] = data.problems
    assert "config.yaml: unreadable YAML" in problem
    assert load.select(data).included.empty


def test_figure3_without_coevolving_runs_is_drawn(tmp_path):
    write_sweep(tmp_path / "runs", robots=["walker"], conditions=["fixed"], seeds=range(3))
    ctx = compute(load.load([tmp_path / "runs"]), FAST)
    result = figmod.figure3(ctx, tmp_path / "out")
    assert not result.missing and all(p.exists() for p in result.paths)


def test_no_runs_exits_non_zero_with_the_message(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 1
    assert f"no runs under {tmp_path / 'empty'}" in capsys.readouterr().err


def test_a_missing_condition_shrinks_the_bonferroni_family_and_the_report_says_so(tmp_path):
    write_sweep(tmp_path / "runs", robots=["walker"], conditions=["fixed", "coevolving"],
                seeds=range(4))
    _, _, report = analyse([tmp_path / "runs"], tmp_path / "out", FAST)
    text = report.read_text()
    assert ("walker, re-test of the best individual (final.json): the Bonferroni family shrank "
            "from 3 to 1 (p × 1); not compared: coevolving vs pre_evolved, pre_evolved vs fixed "
            "(no pre_evolved data)") in text


def test_the_report_says_the_compute_each_group_used(tmp_path):
    """Steps and core-hours per robot × condition: wall time of the last row × workers."""
    paths = write_sweep(tmp_path / "runs", robots=["walker"], conditions=["fixed"], seeds=range(2))
    data = load.load([tmp_path / "runs"])
    walls = [float(pd.read_csv(p / "generations.csv")["wall_time"].iloc[-1]) for p in paths]
    steps = [float(pd.read_csv(p / "generations.csv")["steps"].iloc[-1]) for p in paths]
    assert "evaluation.workers" not in data.runs.columns  # a config without it: one worker
    assert report_mod.core_hours(data.runs) == pytest.approx(sum(walls) / 3600)
    two = data.runs.assign(**{"evaluation.workers": 2})
    assert report_mod.core_hours(two) == pytest.approx(2 * sum(walls) / 3600)
    ctx = compute(data, FAST)
    [row] = report_mod.run_counts(ctx).to_dict("records")
    assert row["env steps (M)"] == f"{sum(steps) / 1e6:,.2f}"


def test_embedded_tables_follow_their_files_and_stale_ones_are_caught(tmp_path, capsys):
    from analysis import embed

    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "stats.md").write_text("| a |\n|---|\n| 1 |\n")
    page = tmp_path / "page.md"
    page.write_text("# R\n\nprose\n<!-- embed: t/stats.md -->\nold\n<!-- end embed -->\nmore\n")
    assert embed.main([str(page), "--check"]) == 1
    assert "stale blocks: t/stats.md" in capsys.readouterr().err
    assert embed.main([str(page)]) == 0
    assert page.read_text() == ("# R\n\nprose\n<!-- embed: t/stats.md -->\n| a |\n|---|\n| 1 |\n"
                                "<!-- end embed -->\nmore\n")
    assert embed.main([str(page), "--check"]) == 0
    # the file's title goes (the page has its own); its links and images point from the page
    (tmp_path / "t" / "show.md").write_text("# Title\n\n![](a.gif) [b](sub/b.csv) "
                                            "[w](https://x.org/y) [h](#here)\n")
    page.write_text("<!-- embed: t/show.md -->\n<!-- end embed -->\n")
    assert embed.main([str(page)]) == 0
    assert page.read_text() == ("<!-- embed: t/show.md -->\n![](t/a.gif) [b](t/sub/b.csv) "
                                "[w](https://x.org/y) [h](#here)\n<!-- end embed -->\n")
    page.write_text("<!-- embed: t/missing.md -->\n<!-- end embed -->\n")
    assert embed.main([str(page)]) == 2
    assert "embedded file t/missing.md does not exist" in capsys.readouterr().err
    page.write_text("<!-- embed: t/stats.md -->\nnever closed\n")
    assert embed.main([str(page)]) == 2
    assert "without '<!-- end embed -->'" in capsys.readouterr().err


def test_config_columns_are_the_run_s_resolved_config(tmp_path):
    """A saved .hydra/config.yaml may keep an interpolation only the run could resolve
    (workers = ${coevolve_cores:}, the cores of the machine it ran on): the columns, and the
    core-hours, come from provenance.json's resolved copy."""
    run = write_run(tmp_path / "walker" / "fixed" / "seed_0", condition="fixed")
    hydra_cfg = run / ".hydra" / "config.yaml"
    hydra_cfg.write_text(hydra_cfg.read_text() + "evaluation:\n  workers: ${coevolve_cores:}\n")
    prov = json.loads((run / "provenance.json").read_text())
    prov["config"]["evaluation"] = {"workers": 2}
    (run / "provenance.json").write_text(json.dumps(prov))
    data = load.load([tmp_path])
    assert not data.problems
    assert data.runs["evaluation.workers"].tolist() == [2]
    wall = float(pd.read_csv(run / "generations.csv")["wall_time"].iloc[-1])
    assert report_mod.core_hours(data.runs) == pytest.approx(2 * wall / 3600)



def test_the_same_runs_draw_the_same_bytes(tmp_path):
    """PDFs carry no creation date: a regenerated report changes only where its data did."""
    write_sweep(tmp_path / "runs", robots=["walker"], conditions=["fixed", "coevolving"],
                seeds=range(3))
    analyse([tmp_path / "runs"], tmp_path / "a", FAST)
    time.sleep(1.1)  # a creation date (whole seconds) would now differ
    analyse([tmp_path / "runs"], tmp_path / "b", FAST)
    for name in ("figure2.pdf", "figure2.png", "figure3.pdf", "figure4.pdf", "seeds.pdf",
                 "runs_walker_fixed.png", "runs_walker_coevolving.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


# ------------------------------------ issue 16: robust aggregates, several robots, families
class _Draws:
    """A stand-in generator whose `integers` returns given draws (a hand-computed bootstrap)."""

    def __init__(self, *draws):
        self.draws = list(draws)

    def integers(self, low, high, size):
        out = np.asarray(self.draws.pop(0))
        assert out.shape == tuple(size) and out.min() >= low and out.max() < high
        return out


def test_iqm_is_rliables_interquartile_mean():
    # 8 scores: 25 % trimmed at each end = the 4 middle ones; the outlier does not move it
    assert stats.iqm([7, 1, 100, 3, 2, 6, 5, 4]) == 4.5
    x = np.random.default_rng(1).gamma(2.0, 3.0, size=(10, 3))
    assert stats.iqm(x) == pytest.approx(np.sort(x.ravel())[7:23].mean())  # 30 → 15 middle
    assert stats.iqm(x, axis=0) == pytest.approx(np.sort(x, axis=0)[2:8].mean(axis=0))


def test_stratified_bootstrap_by_hand():
    """Runs are resampled within each task (column), and the CI is numpy's percentiles of the
    resampled statistic at 5 % and 95 % (arch's percentile interval, as rliable uses it)."""
    scores = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]])
    draws = np.array([[[0, 2], [0, 2], [1, 2]],    # column 0: 1, 1, 2; column 1: 30, 30, 30
                      [[2, 0], [2, 1], [2, 1]]])   # column 0: 3, 3, 3; column 1: 10, 20, 20
    low, high = stats.stratified_bootstrap_ci(
        scores, lambda r: r.reshape(len(r), -1).mean(axis=1), n_resamples=2,
        rng=_Draws(draws))
    means = [(1 + 1 + 2 + 90) / 6, (9 + 50) / 6]  # 15.67 and 9.83
    assert (low, high) == pytest.approx((means[1] + 0.05 * (means[0] - means[1]),
                                         means[1] + 0.95 * (means[0] - means[1])))
    # the IQM's: one task, 4 runs (trim_mean cuts 1 of 4 at each end)
    low, high = stats.iqm_ci([0.0, 1.0, 2.0, 10.0], n_resamples=3, rng=_Draws(
        np.array([[0, 0, 1, 1], [3, 3, 3, 2], [0, 1, 2, 3]])[..., None]))
    # resamples 0,0,1,1 → 0.5; 10,10,10,2 → 10; 0,1,2,10 → 1.5; percentiles 5 % and 95 %
    assert (low, high) == pytest.approx((0.5 + 0.1 * 1.0, 1.5 + 0.9 * 8.5))
    assert np.isnan(stats.iqm_ci([4.0], n_resamples=10, rng=np.random.default_rng(0))).all()


def test_a12_ci_resamples_each_group_alone():
    a, b = np.array([3.0, 1.0, 4.0]), np.array([1.0, 5.0])
    ra = np.array([[0, 0, 0], [1, 1, 1]])  # 3,3,3 and 1,1,1
    rb = np.array([[0, 0], [1, 0]])        # 1,1 and 5,1
    low, high = stats.a12_ci(a, b, n_resamples=2, rng=_Draws(ra, rb))
    # 3,3,3 vs 1,1: A12 = 1; 1,1,1 vs 5,1: (0 + 0.5 · 3) / 6 = 0.25
    assert (low, high) == pytest.approx((0.25 + 0.05 * 0.75, 0.25 + 0.95 * 0.75))
    x = np.random.default_rng(2).integers(0, 5, size=(50, 7)).astype(float)
    y = np.random.default_rng(3).integers(0, 5, size=(50, 6)).astype(float)
    assert stats.a12_many(x, y) == pytest.approx([stats.a12(u, v)
                                                  for u, v in zip(x, y, strict=True)])


def test_robust_aggregates_are_columns_added_after_the_others(tmp_path):
    """groups.csv, stats.csv and claims.csv keep every earlier column in its place: the new
    ones come last, so a table made before them is a prefix of each of its rows."""
    from analysis.claims import claims_table

    write_sweep(tmp_path, robots=["walker"], conditions=["fixed", "coevolving", "pre_evolved"],
                seeds=range(6), n_generations=10)
    ctx = compute(load.load([tmp_path]), FAST)
    assert list(ctx.groups.columns)[-3:] == ["iqm", "iqm_ci_low", "iqm_ci_high"]
    table = report_mod.stats_table(ctx)
    assert list(table.columns)[:16] == [
        "robot", "measure", "a", "b", "n_a", "n_b", "mean_a", "mean_b", "median_a", "median_b",
        "U", "p", "family_size", "p_bonferroni", "A12", "significant"]
    assert list(table.columns)[-13:] == [
        "confidence", "resamples", "bootstrap_seed", "alpha", "A12_ci_low", "A12_ci_high",
        "seeds_needed", "iqm_a", "iqm_ci_low_a", "iqm_ci_high_a", "iqm_b", "iqm_ci_low_b",
        "iqm_ci_high_b"]
    assert list(claims_table(ctx).columns)[-4:] == ["A12_ci_low", "A12_ci_high", "iqm_a", "iqm_b"]
    for row in table.itertuples():
        assert row.A12_ci_low <= row.A12 <= row.A12_ci_high
    g = ctx.groups
    assert ((g["iqm_ci_low"] <= g["iqm"]) & (g["iqm"] <= g["iqm_ci_high"])).all()
    assert compute(load.load([tmp_path]), FAST).groups.equals(g)  # seeded: the same again


def test_families_from_the_conditions_present():
    # the paper's robots keep the paper's family; a plugin's condition is compared with the rest
    assert stats.comparisons_for("walker", ["fixed", "coevolving", "pre_evolved", "body_first"]
                                 ) == [("coevolving", "fixed"), ("coevolving", "pre_evolved"),
                                       ("pre_evolved", "fixed"), ("body_first", "fixed"),
                                       ("body_first", "coevolving"), ("body_first", "pre_evolved")]
    assert stats.comparisons_for("chain7", ["coevolving", "pre_evolved", "fixed"]) == [
        ("coevolving", "pre_evolved")]
    chosen = [("coevolving", "fixed")]
    assert stats.comparisons_for("chain7", ["coevolving"], chosen) == chosen


def test_compare_chooses_the_families_and_names_an_unknown_condition(tmp_path, capsys):
    from analysis.synthetic import write_study

    write_study(tmp_path / "runs", seeds=range(3), n_generations=8)
    out = tmp_path / "out"
    assert main([str(tmp_path / "runs"), "--out", str(out), "--resamples", "50",
                 "--curve-resamples", "20", "--grid-points", "5",
                 "--compare", "coevolving:fixed,coevolving:pre_evolved"]) == 0
    table = pd.read_csv(out / "stats.csv")
    made = set(zip(table["robot"], table["a"], table["b"], table["family_size"], strict=True))
    assert made == {("walker", "coevolving", "fixed", 2),
                    ("walker", "coevolving", "pre_evolved", 2),
                    ("cheetah", "coevolving", "fixed", 2),
                    ("cheetah", "coevolving", "pre_evolved", 2),
                    ("chain7", "coevolving", "pre_evolved", 1)}
    assert ("chain7, best post-evaluation at the end of the budget: the Bonferroni family shrank "
            "from 2 to 1 (p × 1); not compared: coevolving vs fixed (no fixed data)"
            ) in (out / "report.md").read_text()
    capsys.readouterr()
    assert main([str(tmp_path / "runs"), "--out", str(out), "--compare", "coevolvng:fixed"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["analysis: --compare coevolvng:fixed: no run has condition 'coevolvng' (the "
                   "runs' conditions: fixed, coevolving, pre_evolved)"]
    for bad, why in (("coevolving", "is not a comparison CONDITION:CONDITION"),
                     ("fixed:fixed", "compares fixed with itself"),
                     ("a:b,b:a", "is given twice")):
        with pytest.raises(SystemExit) as exit_:
            main([str(tmp_path / "runs"), "--compare", bad])
        assert exit_.value.code == 2 and why in capsys.readouterr().err


def test_unknown_robots_and_conditions_get_labels_colours_and_a_place():
    from analysis import display

    hexapod = display.robot_display("hexapod")
    assert hexapod.label == "hexapod" and not hexapod.evolved_bauplan
    assert hexapod.comparisons is None
    known = [display.robot_display(r).color for r in ("walker", "cheetah", "chain7", "chain13")]
    assert len(set(known)) == 4 and hexapod.color not in known
    assert display.ordered_robots(["hexapod", "chain7", "walker", None, "ant"]) == [
        "walker", "chain7", "ant", "hexapod"]
    assert display.ordered_conditions(["body_first", "pre_evolved", "fixed"]) == [
        "fixed", "pre_evolved", "body_first"]
    late = display.condition_display("body_first")
    paper = [display.condition_display(c).color for c in display.PAPER_CONDITIONS]
    assert late.label == "body_first" and late.color not in paper and not late.paper


@pytest.fixture(scope="module")
def study_mix(tmp_path_factory):
    """The issue-16 study's robots, with holes: walker (three conditions), cheetah without
    pre-evolved runs, chain7 co-evolving and pre-evolved, and a plugin's robot; bodies drawn."""
    from analysis.synthetic import write_study

    root = tmp_path_factory.mktemp("mix")
    design = {"walker": ("fixed", "coevolving", "pre_evolved"),
              "cheetah": ("fixed", "coevolving"), "chain7": ("coevolving", "pre_evolved"),
              "hexapod": ("fixed", "coevolving")}
    write_study(root / "runs", design, seeds={"walker": range(7), "cheetah": range(3),
                                              "chain7": range(4), "hexapod": range(3)},
                n_generations=12, write_best=True)
    ctx, results, report = analyse([root / "runs"], root / "out", FAST)
    return ctx, {r.key: r for r in results}, report.read_text()


def test_every_figure_takes_the_robots_present(study_mix):
    ctx, figs, text = study_mix
    assert not [f.key for f in figs.values() if f.missing]
    assert "(left to right: Walker2D, HalfCheetah, hexapod)" in figs["figure2"].caption
    assert "(7-element chain)" in figs["figure6"].caption
    assert figs["figure4"].notes == ["cheetah pre-evolved: no runs found"]  # not the hexapod's
    assert figs["figure6"].notes == []
    # Figures 5 and 7 draw the bodies of the robots coevolve.body knows; the plugin's robot,
    # which it does not, is a note
    assert "walker n = 7, cheetah n = 3" in figs["figure5"].caption
    assert any(n.startswith("hexapod: its bodies cannot be drawn") for n in figs["figure5"].notes)
    assert figs["figure7"].paths and "chain7 n = 4" in figs["figure7"].caption
    per_seed = [k for k in figs if k.startswith("runs_")]
    assert per_seed == ["runs_walker_fixed", "runs_walker_coevolving", "runs_walker_pre_evolved",
                        "runs_cheetah_fixed", "runs_cheetah_coevolving",
                        "runs_chain7_coevolving", "runs_chain7_pre_evolved",
                        "runs_hexapod_fixed", "runs_hexapod_coevolving"]
    assert all([p.suffix for p in figs[k].paths] == [".png"] for k in per_seed)
    for key in per_seed:
        assert f"]({key}.png)" in text


def test_several_robots_in_the_tables_in_display_order(study_mix):
    ctx, figs, text = study_mix
    from analysis.claims import claims_table

    assert list(dict.fromkeys(ctx.groups["robot"])) == ["walker", "cheetah", "chain7", "hexapod"]
    families = {(r, a, b): n for r, a, b, n in ctx.comparisons[
        ["robot", "a", "b", "family_size"]].drop_duplicates().itertuples(index=False)}
    assert families == {("walker", "coevolving", "fixed"): 3,
                        ("walker", "coevolving", "pre_evolved"): 3,
                        ("walker", "pre_evolved", "fixed"): 3,
                        ("cheetah", "coevolving", "fixed"): 1,
                        ("chain7", "coevolving", "pre_evolved"): 1,
                        ("hexapod", "coevolving", "fixed"): 1}
    claims = claims_table(ctx)
    assert list(dict.fromkeys(claims["robot"])) == ["walker", "cheetah", "chain7", "hexapod"]
    assert set(claims.loc[claims["robot"] == "hexapod", "figure"]) == {"Fig. 3"}  # rates only
    assert "chain7: co-evolving beats pre-evolved" in set(claims["claim"])
    # the seeds figure: a panel per comparison, a line per robot that made it
    assert figs["seeds"].paths and "Seeds a significant result would need" in text


def test_seeds_needed_per_robot_and_comparison(study_mix):
    ctx, _, _ = study_mix
    for row in ctx.comparisons.itertuples():
        if row.significant:
            assert np.isnan(row.seeds_needed)
        else:
            assert row.seeds_needed == stats.seeds_needed(row.A12, 0.05 / row.family_size)
            assert stats.power_at(row.A12, 0.05 / row.family_size, row.seeds_needed) >= 0.8
            assert stats.power_at(row.A12, 0.05 / row.family_size, row.seeds_needed - 1) < 0.8


def test_seeds_option_keeps_a_milestone_of_the_first_seeds(tmp_path):
    """A study that added seeds later still reports its first seeds alone (--seeds 0-1)."""
    write_sweep(tmp_path, robots=("walker",), conditions=("fixed", "coevolving"), seeds=range(4))
    data = load.load([tmp_path])
    sel = load.select(data, seeds=load.parse_seeds("0-1"))
    assert sorted(set(sel.included["seed"])) == [0, 1]
    left = sel.excluded[sel.excluded["seed"] >= 2]
    assert len(left) == 4 and left["reason"].str.contains("--seeds").all()
    assert load.parse_seeds("0,2,5-7") == (0, 2, 5, 6, 7)
    with pytest.raises(argparse.ArgumentTypeError, match="e.g. 0-9"):
        load.parse_seeds("a-b")
    with pytest.raises(argparse.ArgumentTypeError, match="larger"):
        load.parse_seeds("5-2")
