"""What the evolved robots do: every best individual's re-test episodes, and the best run of each
robot and condition drawn.

    python -m analysis.showcase <sweep dirs> --out DIR

For every finished run it plays the final re-test episodes of the run's best individual again
(the very episodes `final.json` scored: their returns are checked against it, so a mismatch
says the code changed) and records how long each lasted and why it ended, a direct view of the
gait (a walker that falls ends early, by its task's height, pitch or contact rule; a full
episode is 1000 steps). The run whose best individual re-tested
highest, per robot and condition, has its re-test episode of median return drawn as a small GIF
`<robot>_<condition>.gif`. Writes `episodes.csv`, the GIFs and `showcase.md`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import pandas as pd

from coevolve import numerics, rundir
from coevolve.evolution.engine import Individual
from coevolve.evolution.evaluation import Evaluator
from coevolve.evolution.seeds import Purpose, seed_for
from coevolve.render import RenderError, Run, load_run, render_episode, save_gif
from coevolve.world.tasks import ENDINGS

from . import load
from .display import condition_sort_key, label, robot_label, robot_sort_key
from .report import md_table

GIF_SIZE = (320, 214)
GIF_EVERY = 3  # every 3rd step: 20 frames per second of simulated time, real time


def retest_episodes(run: Run) -> list[dict[str, object]]:
    """The final re-test episodes of `run`'s best individual, played again: steps, return and
    why each ended (the termination rules, and the fall links on the floor)."""
    stream = run.settings.stream
    evaluator = Evaluator(run.spec)
    try:
        rows = []
        for e in range(run.settings.final_episodes):
            r = render_episode(evaluator, run, seed_for(stream, Purpose.FINAL_TEST, e),
                               seed_for(stream, Purpose.FINAL_TEST, e, 1), every=None)
            rows.append({"episode": e, "steps": r.steps, "return": r.ret,
                         "ended_by": r.end.label, "fall_contacts": "+".join(r.end.fall_contacts)})
    finally:
        evaluator.close()
    return rows


class MovedOn(RuntimeError):
    """Runs have a newer best individual than the milestone asked for (extended since)."""


def analysed_runs(dirs: rundir.Dirs, milestone: float | None = None,
                  seeds: Collection[int] | None = None) -> tuple[pd.DataFrame, dict[str, Run]]:
    """Every finished run (with `milestone`: as it stood then, its best individual and re-test
    of then, kept under milestones/ when it was extended since; with `seeds`: of those seeds,
    as the statistics beside it), by path."""
    runs = load.select(load.load(dirs, milestone), seeds=seeds).included
    out, moved = {}, []
    for _, r in runs.iterrows():
        run = load_run(r["path"])
        if milestone is not None:
            try:
                best = load.analysed_best(r) if r["best_dir"] else None
            except load.LaterBest:
                best = None
            if best is None:
                moved.append(r["path"])
                continue
            final = rundir.final_at(Path(r["path"]), milestone) or {}
            run = dataclasses.replace(run, best=Individual.from_arrays(best),
                                      final_returns=tuple(final.get("returns", ())))
        out[r["path"]] = run
    if moved:
        raise MovedOn(f"{len(moved)} runs were extended past the {milestone:,.0f}-step "
                      f"milestone before their best individual of then was kept (e.g. "
                      f"{moved[0]}): the drawings of the milestone stay as they are")
    return runs, out


def episodes_table(runs: pd.DataFrame, played_runs: dict[str, Run]) -> pd.DataFrame:
    """One row per re-test episode of every run's best individual."""
    rows = []
    for _, r in runs.iterrows():
        run = played_runs[r["path"]]
        played = retest_episodes(run)
        stored = list(run.final_returns or [])
        same = [p["return"] for p in played] == stored[:len(played)]
        for p in played:
            rows.append({"robot": r["robot"], "condition": r["condition"], "seed": r["seed"],
                         "path": r["path"], **p, "matches_final_json": same})
    return pd.DataFrame(rows, columns=["robot", "condition", "seed", "path", "episode", "steps",
                                       "return", "ended_by", "fall_contacts",
                                       "matches_final_json"])


def in_display_order(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows by robot, then condition, in display order (walker before chain7, fixed first)."""
    keys = [(robot_sort_key(r), condition_sort_key(c))
            for r, c in zip(frame["robot"], frame["condition"], strict=True)]
    order = sorted(range(len(frame)), key=keys.__getitem__)
    return frame.iloc[order].reset_index(drop=True)


def median_episode(episodes: pd.DataFrame) -> pd.Series:
    """A run's typical re-test episode: the one of median return (the lower of the two middle
    ones for an even count), not the first, which may be its one fall."""
    ranked = episodes.sort_values(["return", "episode"], kind="stable")
    return ranked.iloc[(len(ranked) - 1) // 2]


def draw_best(episodes: pd.DataFrame, played_runs: dict[str, Run], out: Path) -> pd.DataFrame:
    """Per robot and condition, the run with the best mean re-test: its median re-test episode
    as a GIF. Returns the chosen runs, with the episode drawn."""
    means = (episodes.groupby(["robot", "condition", "seed", "path"], as_index=False)
             .agg(retest=("return", "mean"), steps=("steps", "mean")))
    best = in_display_order(
        means.loc[means.groupby(["robot", "condition"])["retest"].idxmax()])
    gifs, drawn = [], []
    for _, b in best.iterrows():
        episode = median_episode(episodes[episodes["path"] == b["path"]])
        e = int(episode["episode"])
        run = played_runs[b["path"]]
        evaluator = Evaluator(run.spec)
        try:
            stream = run.settings.stream
            r = render_episode(evaluator, run, seed_for(stream, Purpose.FINAL_TEST, e),
                               seed_for(stream, Purpose.FINAL_TEST, e, 1), GIF_SIZE, GIF_EVERY)
        finally:
            evaluator.close()
        gifs.append(save_gif(r.frames, out / f"{b['robot']}_{b['condition']}.gif",
                             r.frame_seconds).name)
        drawn.append(f"episode {e}: {r.steps} steps ({r.end.label}), "
                     f"return {r.ret:.1f}")
    return best.assign(gif=gifs, drawn=drawn)


def ended_by_shares(episodes: pd.DataFrame, rules: Collection[str] = ENDINGS) -> str:
    """'62 / 34 / — %': the share of `episodes` each termination rule of ENDINGS ended, '—'
    for a rule their tasks lack (`rules`: the walker has no fall links, the chains no rule)."""
    failed = [set(e.split("+")) for e in episodes["ended_by"]]
    return " / ".join(f"{100 * sum(rule in f for f in failed) / len(failed):.0f}"
                      if rule in rules else "—" for rule in ENDINGS) + " %"


def write_md(episodes: pd.DataFrame, best: pd.DataFrame, out: Path,
             endings: Mapping[str, Collection[str]]) -> Path:
    """showcase.md; `endings` are the termination rules of each run's task, by path."""
    per = (episodes.groupby(["robot", "condition"], as_index=False)
           .agg(runs=("seed", "nunique"), episodes=("steps", "size"),
                median_steps=("steps", "median"), mean_steps=("steps", "mean"),
                full_length=("steps", lambda s: float((s >= 1000).mean())),
                mean_return=("return", "mean")))
    per = in_display_order(per)
    per["full_length"] = [f"{100 * f:.0f} %" for f in per["full_length"]]
    shares = {key: ended_by_shares(g, {rule for path in g["path"] for rule in endings[path]})
              for key, g in episodes.groupby(["robot", "condition"])}
    per["ended_by"] = [shares[key] for key in zip(per["robot"], per["condition"], strict=True)]
    per["condition"] = per["condition"].map(label)
    lines = ["# The evolved robots", "",
             "Every finished run's best individual, played again on its 10 final re-test "
             "episodes (`episodes.csv`); an episode lasts at most 1000 steps (16.5 s), less "
             "when the robot falls (its task's termination rule). *Ended by* is the share of "
             "episodes each rule ended (torso too low, pitched too far, a fall link on the "
             "floor; one episode may fail several at once).", "",
             md_table(per, [("robot", "robot"), ("condition", "condition"), ("runs", "runs"),
                            ("episodes", "episodes"), ("median_steps", "median steps"),
                            ("mean_steps", "mean steps"), ("full_length", "1000 steps"),
                            ("ended_by", "ended by " + " / ".join(ENDINGS)),
                            ("mean_return", "mean return")]), ""]
    if not episodes["matches_final_json"].all():
        bad = sorted(set(episodes.loc[~episodes["matches_final_json"], "path"]))
        lines += ["**Not reproduced** (the re-test returns differ from final.json): "
                  + ", ".join(bad), ""]
    lines += ["The best run of each robot and condition (highest mean re-test), its re-test "
              "episode of median return:", ""]
    for _, b in best.iterrows():
        lines += [f"- {robot_label(b['robot'])}, {label(b['condition'])}, seed {b['seed']}: "
                  f"re-test {b['retest']:.1f}, episodes of {b['steps']:.0f} steps on average; "
                  f"drawn: {b['drawn']} (`{b['path']}`)", "", f"  ![]({b['gif']})", ""]
    path = out / "showcase.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.showcase", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="+", metavar="SWEEP_DIR")
    p.add_argument("--out", default="figures/showcase", type=Path)
    p.add_argument("--budget", type=float, default=None, metavar="STEPS",
                   help="a milestone: the runs as they stood when they finished this budget")
    p.add_argument("--seeds", type=load.parse_seeds, default=None, metavar="SEEDS",
                   help="only these seeds, e.g. 0-9 (as python -m analysis --seeds; default: "
                   "every seed found)")
    args = p.parse_args(argv)
    try:
        runs, played_runs = analysed_runs(args.dirs, args.budget, args.seeds)
        episodes = episodes_table(runs, played_runs)
    except MovedOn as err:
        print(f"analysis.showcase: {err}")
        return 0
    except (FileNotFoundError, rundir.RunDirError, RenderError) as err:
        print(f"analysis.showcase: {err}", file=sys.stderr)
        return 2
    if episodes.empty:
        print("analysis.showcase: no finished runs", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    episodes.to_csv(args.out / "episodes.csv", index=False)
    best = draw_best(episodes, played_runs, args.out)
    path = write_md(episodes, best, args.out,
                    {path: run.spec.robot_task.endings for path, run in played_runs.items()})
    print(f"analysis.showcase: {episodes['path'].nunique()} runs; wrote {path}")
    return 0 if episodes["matches_final_json"].all() else 1


if __name__ == "__main__":
    numerics.ensure_pinned()  # the re-test episodes must be computed as the runs computed them
    sys.exit(main())
