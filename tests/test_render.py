"""Rendering (coevolve.render) and the body panels of Figures 5 and 7 (analysis.bodies).

Everything runs headless (PyBullet DIRECT, software renderer) on tiny real runs: two walker seeds
of a few thousand steps, made once for the module in this process.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from coevolve import render, robots
from coevolve.config import CONFIG_DIR
from coevolve.evolution.evaluation import Evaluator
from coevolve.evolution.seeds import Purpose, seed_for
from coevolve.robots import simulator
from coevolve.world import Simulator, episode

RUN = ("robot=walker", "condition=coevolving", "budget.steps=2500", "es.pairs=5",
       "evaluation.workers=1")
SMALL = (64, 48)


def _run(run_dir: Path, seed: int) -> Path:
    """A real run, as `python -m coevolve` makes it (Hydra's compose API, in this process)."""
    from hydra import compose, initialize_config_dir

    from coevolve.config import register
    from coevolve.runner import run

    register()
    overrides = [*RUN, f"seed={seed}"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    run(cfg, run_dir, overrides)
    return run_dir


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("render") / "sweep"
    for seed in (0, 1):
        _run(root / "walker" / "coevolving" / f"seed_{seed}", seed)
    return root


@pytest.fixture(scope="module")
def run_dir(sweep) -> Path:
    return sweep / "walker" / "coevolving" / "seed_0"


def _frames(path: Path) -> list[np.ndarray]:
    im = Image.open(path)
    out = []
    for i in range(im.n_frames):
        im.seek(i)
        out.append(np.asarray(im.convert("RGB")))
    return out


def _not_blank(image: np.ndarray) -> None:
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.std() > 10.0  # sky, ground and robot, not one flat colour
    rgb = image.astype(int)
    orange = rgb[..., 0] - rgb[..., 2] > 80  # the torso; sky, ground and limbs are not
    assert orange.sum() >= 2, "no torso-coloured pixels: the robot is not in the picture"


# ------------------------------------------------------------------------------- the hook
def test_on_step_hook_sees_every_step_and_changes_nothing(run_dir):
    r = render.load_run(run_dir)
    ev = Evaluator(r.spec)
    try:
        world, noise = (seed_for(r.settings.stream, Purpose.POST_EVAL, 0),
                        seed_for(r.settings.stream, Purpose.POST_EVAL, 0, 1))
        plain = render.render_episode(ev, r, world, noise, every=None)
        calls: list[int] = []
        sim: Simulator = ev.sim
        start = sim.reset(r.best.body, world)
        from coevolve.brain import Policy

        policy = Policy(ev.network, r.best.brain, r.best.mean, r.best.std, noise_seed=noise,
                        action_noise_std=r.spec.action_noise, max_steps=r.spec.world.max_steps)
        hooked = sim.run(start, policy, on_step=calls.append)
    finally:
        ev.close()
    assert calls == list(range(hooked.steps + 1))  # 0 at the start, then after every step
    assert hooked.ret == plain.ret and hooked.steps == plain.steps


# ------------------------------------------------------------------------------- pictures
def test_episode_frames_are_the_size_asked_not_blank_and_move(run_dir):
    r = render.load_run(run_dir)
    ev = Evaluator(r.spec)
    try:
        out = render.render_episode(ev, r, seed_for(r.settings.stream, Purpose.POST_EVAL, 0),
                                    seed_for(r.settings.stream, Purpose.POST_EVAL, 0, 1),
                                    size=SMALL, every=2,
                                    max_steps=30, masks=True)
    finally:
        ev.close()
    assert len(out.frames) == out.steps // 2 + 1 >= 5
    assert out.frame_seconds == pytest.approx(2 * 0.0165)
    for frame, mask in zip(out.frames, out.masks, strict=True):
        assert frame.shape == (SMALL[1], SMALL[0], 3)
        _not_blank(frame)
        assert mask.sum() >= 20  # robot pixels
    # the robot moves under its torques: every frame differs from the one before
    assert all(np.any(a != b) for a, b in zip(out.frames[:-1], out.frames[1:], strict=True))


def test_a_still_scene_renders_identically():
    """Frames differ because the robot moves, not because rendering is noisy."""
    sim = simulator("walker")
    try:
        robot, _ = sim.build(sim.body.zeros())
        render.prepare(sim.client, robot.uid, robot.plane)
        cam = render.Camera(80, 60, 0.8, 2.0)
        a, b = cam.shoot(sim.client, 0.0, robot.uid)[0], cam.shoot(sim.client, 0.0, robot.uid)[0]
        moved = cam.shoot(sim.client, 0.3, robot.uid)[0]
    finally:
        sim.close()
    assert np.array_equal(a, b) and not np.array_equal(a, moved)


def test_cli_writes_body_png_and_a_real_time_gif(run_dir, tmp_path, capsys):
    out = tmp_path / "r"
    code = render.main([str(run_dir), "--size", "72x40", "--steps", "24", "--out", str(out)])
    assert code == 0
    body = np.asarray(Image.open(out / "body.png").convert("RGB"))
    assert body.shape == (40, 72, 3)
    _not_blank(body)
    gif = Image.open(out / "episode.gif")
    assert gif.size == (72, 40)
    frames = _frames(out / "episode.gif")
    for f in frames:
        _not_blank(f)
    durations = []
    for i in range(gif.n_frames):
        gif.seek(i)
        durations.append(gif.info["duration"])
    assert sum(durations) == pytest.approx(13 * 2 * 16.5, abs=10)  # 13 frames of 33 ms
    text = capsys.readouterr().out
    assert "return" in text and "not comparable" in text  # cut at 24 steps
    steps, end = re.search(r"over (\d+) steps, ended by ([a-z+ ]+) \(", text).groups()
    assert (int(steps) == 24) == (end == episode.TIME_LIMIT)  # a fall names its rule


def test_default_body_of_the_run_and_of_a_robot(run_dir, tmp_path):
    assert render.main([str(run_dir), "--default", "--size", "50x70",
                        "--out", str(tmp_path / "a")]) == 0
    image = np.asarray(Image.open(tmp_path / "a" / "body_default.png").convert("RGB"))
    assert image.shape == (70, 50, 3)
    _not_blank(image)
    assert render.main(["chain7", "--default", "--size", "90x40",
                        "--out", str(tmp_path / "b")]) == 0
    _not_blank(np.asarray(Image.open(tmp_path / "b" / "chain7_default.png").convert("RGB")))
    assert render.main(["nowhere", "--default"]) == 2


def test_bodies_share_one_scale():
    from coevolve.robots import make_body

    body = make_body("walker")
    big = np.full(body.n_genes, 3.0)  # every gene at the top of its range: a bigger walker
    small, large = render.render_bodies([(body, body.zeros()), (body, big)], (60, 80))
    robot = [(im[..., 2].astype(int) - im[..., 0] > 60) | (im[..., 0].astype(int) - im[..., 2] > 80)
             for im in (small, large)]  # limbs (blue) and torso (orange) against sky and ground
    assert robot[1].sum() > robot[0].sum() > 10


# -------------------------------------------------------------------------------- returns
def test_rendered_post_evaluation_reproduces_best_npz(run_dir, capsys):
    assert render.main([str(run_dir), "--episodes", "3", "--size", "48x32", "--every", "5",
                        "--out", str(run_dir / "render3")]) == 0
    text = capsys.readouterr().out
    with np.load(run_dir / "best.npz") as z:
        stored = float(z["post_eval"])
    assert f"best.npz post_eval {stored!r}: equal" in text
    returns = [float(line.split("return ")[1].split()[0]) for line in text.splitlines()
               if line.startswith("render: episode ")]
    assert len(returns) == 3 and float(np.mean(returns)) == stored
    for name in ("episode.gif", "episode_1.gif", "episode_2.gif"):
        assert (run_dir / "render3" / name).exists()


def test_final_retest_and_other_seeds(run_dir, capsys):
    assert render.main([str(run_dir), "--final", "--episodes", "2", "--no-video",
                        "--out", str(run_dir / "renderf")]) == 0
    text = capsys.readouterr().out
    stored = json.loads((run_dir / "final.json").read_text())["returns"][:2]
    assert f"vs final.json {stored}: equal" in text
    assert render.main([str(run_dir), "--seed", "5", "--no-video",
                        "--out", str(run_dir / "renders")]) == 0
    assert "SeedSequence([5, 0])" in capsys.readouterr().out
    assert render.main([str(run_dir), "--episodes", "4", "--no-video"]) == 2  # only 3 exist


def test_a_changed_run_is_reported(run_dir, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    with np.load(copy / "best.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["post_eval"] = np.array(float(arrays["post_eval"]) + 1.0)
    np.savez(copy / "best.npz", **arrays)
    assert render.main([str(copy), "--episodes", "3", "--no-video"]) == 1
    assert "DIFFERENT" in capsys.readouterr().out


# -------------------------------------------------------------------------------- writing
def test_gif_durations_follow_simulated_time():
    d = render.gif_durations(100, 2 * 0.0165)
    assert all(x % 10 == 0 and x > 0 for x in d)
    assert abs(sum(d) - 100 * 33) <= 10
    assert abs(sum(d[:37]) - 37 * 33) <= 10


def test_the_system_ffmpeg_is_kept_and_the_bundled_one_is_the_fallback(tmp_path, monkeypatch):
    import imageio_ffmpeg

    system = tmp_path / "ffmpeg"
    system.write_text("#!/bin/sh\nexit 1\n")
    system.chmod(system.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert render.ffmpeg_exe() == str(system)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    bundled = render.ffmpeg_exe()
    assert bundled == imageio_ffmpeg.get_ffmpeg_exe() and os.access(bundled, os.X_OK)


def test_mp4_is_written_by_the_real_encoder_and_decodes_to_every_frame(tmp_path, monkeypatch):
    """With no ffmpeg on PATH (a fresh machine), the bundled encoder writes the MP4; decoded
    back it has every frame, at the exact rate, in the right order, of an odd size padded."""
    import imageio_ffmpeg

    monkeypatch.setenv("PATH", str(tmp_path))  # no system ffmpeg
    n, h, w = 37, 47, 63
    frames = [np.full((h, w, 3), (7 * i, 255 - 7 * i, 128), dtype=np.uint8) for i in range(n)]
    path = render.save_mp4(frames, tmp_path / "e.mp4", 2 * 0.0165)
    assert path == tmp_path / "e.mp4"
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    decoded = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
               for f in reader]
    assert len(decoded) == n
    assert meta["size"] == (w + 1, h + 1)  # H.264 wants even sizes: padded, not scaled
    assert meta["fps"] == pytest.approx(1000 / 33, abs=0.01)
    red = [int(np.median(f[:h, :w, 0])) for f in decoded]
    assert all(abs(r - 7 * i) <= 6 for i, r in enumerate(red)), red


def test_render_writes_gif_and_mp4_with_the_same_frames(run_dir, tmp_path, capsys):
    import re

    import imageio_ffmpeg

    out = tmp_path / "video"
    assert render.main([str(run_dir), "--steps", "30", "--size", "64x48", "--out",
                        str(out)]) == 0
    drawn = int(re.search(r"(\d+) frames\)", capsys.readouterr().out).group(1))
    with Image.open(out / "episode.gif") as gif:
        n_gif = gif.n_frames
    n_mp4, _ = imageio_ffmpeg.count_frames_and_secs(str(out / "episode.mp4"))
    assert n_mp4 == n_gif == drawn > 1


# ------------------------------------------------------------------------ analysis panels
@pytest.fixture
def bodies_only(monkeypatch):
    """analysis.bodies' figures alone (importing it registers them; keep the registry clean)."""
    from analysis import figures as figmod

    monkeypatch.setattr(figmod, "FIGURES", [])
    import analysis.bodies as bodies

    monkeypatch.setattr(figmod, "FIGURES", [bodies.figure5, bodies.figure7])
    return bodies


FAST = dict(resamples=50, curve_resamples=50, grid_points=5)


def test_body_panels_of_a_real_sweep(sweep, tmp_path, bodies_only):
    from analysis.context import Options
    from analysis.pipeline import analyse

    _, results, report = analyse([sweep], tmp_path / "out", Options(**FAST))
    by_key = {r.key: r for r in results}
    f5, f7 = by_key["figure5"], by_key["figure7"]
    assert f5.missing is None
    assert [p.name for p in f5.paths] == ["figure5.png", "figure5.pdf", "figure5_bodies.csv",
                                          "figure5_bodies.md"]
    assert Image.open(f5.paths[0]).size[0] > 300
    assert f5.notes == []  # no cheetah runs: simply absent
    assert "walker n = 2" in f5.caption
    assert f7.missing == "no runs of a robot whose bauplan evolves (the chains)"
    text = report.read_text()
    assert "](figure5.png)" in text and "**Figure 7: co-evolved chains** is not produced" in text


def test_body_panels_label_seed_and_post_eval(sweep, bodies_only):
    from analysis.context import Options
    from analysis.load import load
    from analysis.pipeline import compute

    ctx = compute(load([sweep]), Options(**FAST))
    notes: list[str] = []
    entries = bodies_only._entries(ctx, "walker", notes)
    pictures = bodies_only._pictures("walker", *bodies_only._checked("walker", entries, notes))
    labels = [label for label, _ in pictures]
    stored = []
    for seed in (0, 1):
        with np.load(sweep / "walker" / "coevolving" / f"seed_{seed}" / "best.npz") as z:
            stored.append(float(z["post_eval"]))
    assert labels == ["hand-designed", f"seed 0 · post-eval {stored[0]:.1f}",
                      f"seed 1 · post-eval {stored[1]:.1f}"]
    assert all(im.shape == (190, 150, 3) for _, im in pictures) and not notes


def test_body_changes_are_each_best_bodys_genes_against_the_hand_designed(sweep, tmp_path,
                                                                          bodies_only):
    """Figure 5's table: per run and gene the physical value of best.npz's body, its change from
    the default and its reach (the change over the gene's delta), and the Markdown summary."""
    from analysis.context import Options
    from analysis.pipeline import analyse
    from coevolve.robots import make_body

    _, results, _ = analyse([sweep], tmp_path / "out", Options(**FAST))
    table = pd.read_csv(tmp_path / "out" / "figure5_bodies.csv")
    body = make_body("walker", "tanh")
    assert len(table) == 2 * len(body.genes) and set(table["seed"]) == {0, 1}
    for seed, rows in table.groupby("seed"):
        with np.load(sweep / "walker" / "coevolving" / f"seed_{seed}" / "best.npz") as z:
            genes, post_eval = z["body_genes"], float(z["post_eval"])
        physical = body.physical(genes)
        assert rows["gene"].tolist() == [g.name for g in body.genes]
        assert rows["value"].tolist() == pytest.approx([physical[g.name] for g in body.genes])
        assert (rows["post_eval"] == post_eval).all()
        # tanh genes: the reach is the squashed gene, signed as the physical change (a gene
        # whose delta is negative lowers its trait)
        signs = np.sign([g.delta for g in body.genes])
        assert rows["reach"].tolist() == pytest.approx((np.tanh(genes) * signs).tolist())
    assert table["change"].tolist() == pytest.approx((table["value"] - table["default"]).tolist())
    text = (tmp_path / "out" / "figure5_bodies.md").read_text()
    assert text.startswith("# Figure 5: co-evolved bodies: how far the bodies moved")
    up = int((table[table["gene"] == "thigh_radius"]["change"] > 0).sum())
    assert f"| thigh_radius | m | 0.05 | {up} / {2 - up} |" in text
    assert "figure5_bodies.md" in (tmp_path / "out" / "report.md").read_text()


def test_a_gene_given_no_range_has_no_reach():
    """robot.change_rate=0 freezes every gene (its delta is 0): its reach is 0, not a division
    by zero that would lose Figure 5."""
    from analysis import bodies
    from coevolve.robots import make_body

    body = make_body("walker", "tanh", change_rate=0.0)
    table = bodies.changes("walker", [({"seed": 0, "post_eval": 1.0}, body,
                                       np.ones(body.n_genes))])
    assert len(table) == body.n_genes and (table["reach"] == 0).all()
    assert (table["change"] == 0).all()


def test_body_panels_missing_without_bodies(tmp_path, bodies_only):
    from analysis.context import Options
    from analysis.pipeline import analyse
    from analysis.synthetic import write_sweep

    write_sweep(tmp_path / "s", robots=["walker"], conditions=["fixed", "coevolving"],
                seeds=range(2), n_generations=5)
    _, results, report = analyse([tmp_path / "s"], tmp_path / "out", Options(**FAST))
    by_key = {r.key: r for r in results}
    assert by_key["figure5"].missing == ("no co-evolving runs with a best body: walker: 2 "
                                         "co-evolving runs included, none has best.npz")
    assert not (tmp_path / "out" / "figure5.png").exists()
    assert "**Figure 5: co-evolved bodies** is not produced: no co-evolving runs" \
        in report.read_text()


# ------------------------------------------------------------------------------- showcase
def test_showcase_replays_every_retest_and_draws_the_best_run(sweep, tmp_path):
    from analysis import showcase

    out = tmp_path / "show"
    assert showcase.main([str(sweep), "--out", str(out)]) == 0
    episodes = pd.read_csv(out / "episodes.csv")
    assert len(episodes) == 2 * 10 and episodes["matches_final_json"].all()
    for seed in (0, 1):
        final = json.loads((sweep / "walker" / "coevolving" / f"seed_{seed}" / "final.json")
                           .read_text())
        mine = episodes[episodes["seed"] == seed].sort_values("episode")
        assert mine["return"].tolist() == final["returns"]
        assert (mine["steps"] >= 1).all() and (mine["steps"] <= 1000).all()
    # why each ended: a walker's rules (no fall links), or the clock at its 1000-step cap
    assert set(episodes["ended_by"]) <= {"height", "pitch", "height+pitch", episode.TIME_LIMIT}
    assert ((episodes["ended_by"] == episode.TIME_LIMIT) == (episodes["steps"] >= 1000)).all()
    assert episodes["fall_contacts"].isna().all()
    frames = _frames(out / "walker_coevolving.gif")
    assert frames[0].shape == (showcase.GIF_SIZE[1], showcase.GIF_SIZE[0], 3)
    text = (out / "showcase.md").read_text()
    assert "walker_coevolving.gif" in text
    assert f"| {showcase.ended_by_shares(episodes, ('height', 'pitch'))} |" in text
    # the drawn episode is the best run's median-return one, and its length is the GIF's
    means = episodes.groupby("seed")["return"].mean()
    best = episodes[episodes["seed"] == means.idxmax()]
    typical = showcase.median_episode(best)
    assert sorted(best["return"]).index(typical["return"]) == (len(best) - 1) // 2
    assert f"drawn: episode {int(typical['episode'])}: {int(typical['steps'])} steps" in text
    assert len(frames) == -(-int(typical["steps"]) // showcase.GIF_EVERY) or \
        len(frames) == int(typical["steps"]) // showcase.GIF_EVERY + 1


def test_showcase_counts_each_rule_an_episode_ended_by():
    from analysis import showcase

    ends = pd.DataFrame({"ended_by": ["pitch", "height+pitch", episode.TIME_LIMIT, "contact"]})
    assert showcase.ended_by_shares(ends) == "25 / 50 / 25 %"  # height / pitch / contact
    walker = robots.robot("walker").task.endings  # no fall links: no contact rule
    assert showcase.ended_by_shares(ends[:3], walker) == "33 / 67 / — %"
    assert showcase.ended_by_shares(ends[2:3], robots.robot("chain7").task.endings) == \
        "— / — / — %"


def test_showcase_takes_the_seeds_the_statistics_take(sweep, tmp_path):
    """`--seeds` as in `python -m analysis`: a study's milestone page shows the same runs in its
    tables and its pictures (seeds added later stay out of both)."""
    from analysis import showcase

    out = tmp_path / "show"
    assert showcase.main([str(sweep), "--out", str(out), "--seeds", "1"]) == 0
    episodes = pd.read_csv(out / "episodes.csv")
    assert set(episodes["seed"]) == {1} and len(episodes) == 10


def test_showcase_of_a_damaged_best_individual_is_one_line(sweep, tmp_path, capsys):
    from analysis import showcase

    damaged = tmp_path / "s"
    shutil.copytree(sweep, damaged)
    best = damaged / "walker" / "coevolving" / "seed_1" / "best.npz"
    best.write_bytes(best.read_bytes()[:100])
    assert showcase.main([str(damaged), "--out", str(tmp_path / "show")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"analysis.showcase: {best}: damaged") and "\n" not in err


def test_a_body_newer_than_the_rows_analysed_is_left_out_with_a_note(sweep):
    """At a milestone of a run extended since, best.npz holds a later best individual: Figure 5
    must not draw it as the milestone's body."""
    from analysis import bodies, load
    from analysis.context import Options
    from analysis.pipeline import compute

    ctx = compute(load.load([sweep]), Options(resamples=100, curve_resamples=10))
    notes: list[str] = []
    assert len(bodies._entries(ctx, "walker", notes)) == 2 and not notes
    inc = ctx.selection.included
    ctx.selection.included = inc.assign(final_best_post_eval=inc["final_best_post_eval"] - 1.0)
    assert bodies._entries(ctx, "walker", notes) == []
    assert len(notes) == 2 and "best.npz is a later best individual" in notes[0]
