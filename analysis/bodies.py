"""Figures 5 and 7: the bodies co-evolution found, next to the hand-designed one.

Figure 5 (the robots with a hand-designed bauplan: Walker2D, HalfCheetah) and Figure 7 (those
whose bauplan evolves: the 7- and 13-element chains), each robot with runs in display order:
per robot, a grid of side views. The first picture is the robot's hand-designed (initial) body;
then the best body of every co-evolving run used, sorted by seed, labelled "seed N · post-eval X"
(`best.npz`'s `body_genes` and `post_eval`: the run's best individual and its post-evaluation).
All of a robot's pictures share one scale, so their sizes compare. Bodies are drawn standing as
built (joints at 0) by `coevolve.render` (PyBullet's software renderer, no display), about 10 ms
a body.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coevolve import rundir

from . import load
from .context import Context, FigureResult
from .display import robot_display, robot_label
from .figures import DPI, NO_CHAINS, NO_HAND_DESIGNED, figure_robots, register_figure

CONDITION = "coevolving"
WIDTH = 1300  # pixels (6.5 in at the figures' 200 dpi): pictures are tiled in rows this wide
TITLE_POINTS, LABEL_POINTS = 8, 5.5
CHANGE_COLUMNS = ["robot", "seed", "post_eval", "gene", "unit", "default", "value", "change",
                  "reach"]


def _body_options(row: pd.Series) -> dict[str, float]:
    """The run's body variation ranges from its (flattened) config."""
    from coevolve.robots import body_options

    robot = {k.removeprefix("robot."): v for k, v in row.items()
             if isinstance(k, str) and k.startswith("robot.")
             and v is not None and not (isinstance(v, float) and math.isnan(v))}
    robot["options"] = {k.removeprefix("options."): v for k, v in robot.items()
                        if k.startswith("options.")}
    return dict(body_options(robot))


def _read_best(row: pd.Series) -> tuple[np.ndarray, float, str | None] | None:
    """(body genes, post-evaluation, squash) of the best individual of a run's analysed rows,
    or None (load.analysed_best: raises when it is damaged or a later one)."""
    best = load.analysed_best(row)
    if best is None:
        return None
    squash = (rundir.read_best_body(Path(row["best_dir"] or row["path"])) or {}).get("squash")
    return np.array(best["body_genes"], dtype=float), float(best["post_eval"]), squash


def _why_none(ctx: Context, robot: str) -> str:
    runs = ctx.data.runs
    found = runs[(runs["robot"] == robot) & (runs["condition"] == CONDITION)]
    if found.empty:
        return "no co-evolving runs found"
    inc = ctx.selection.included
    inc = inc[(inc["robot"] == robot) & (inc["condition"] == CONDITION)]
    if inc.empty:
        hint = "" if ctx.options.include_unfinished else "; --include-unfinished uses them"
        return f"{len(found)} co-evolving runs found, none included{hint}"
    return f"{len(inc)} co-evolving runs included, none has best.npz"


def _entries(ctx: Context, robot: str, notes: list[str]) -> list[dict[str, Any]]:
    """The included co-evolving runs of `robot` that have a best body, sorted by seed."""
    inc = ctx.selection.included
    inc = inc[(inc["robot"] == robot) & (inc["condition"] == CONDITION)]
    out, without = [], 0
    for _, row in inc.iterrows():
        try:
            best = _read_best(row)
        except rundir.RunDirError as exc:
            notes.append(f"{robot}: {exc}")
            continue
        except load.LaterBest as exc:
            notes.append(f"{robot}: {exc}; left out")
            continue
        if best is None:
            without += 1
            continue
        genes, post_eval, squash = best
        squash = squash or row.get("body.squash") or "tanh"
        seed = row["seed"]
        out.append({"seed": None if pd.isna(seed) else int(seed), "post_eval": post_eval,
                    "genes": genes, "squash": str(squash), "options": _body_options(row),
                    "path": row["path"]})
    if without and out:
        notes.append(f"{robot}: {without} of {len(inc)} co-evolving runs have no best.npz")
    out.sort(key=lambda e: (e["seed"] is None, e["seed"] or 0, e["path"]))
    return out


def _checked(robot: str, entries: list[dict[str, Any]], notes: list[str]) -> tuple[Any, list]:
    """The hand-designed body, and (entry, body, genes) of each entry whose genes fit its body
    (one built per squash and options; a misfit is a note)."""
    from coevolve.robots import make_body

    bodies: dict[tuple, Any] = {}

    def body_of(squash: str, options: dict[str, float]):
        key = (squash, tuple(sorted(options.items())))
        if key not in bodies:
            bodies[key] = make_body(robot, squash, **options)
        return bodies[key]

    initial = body_of(entries[0]["squash"], entries[0]["options"])
    checked = []
    for e in entries:
        body = body_of(e["squash"], e["options"])
        try:
            checked.append((e, body, body.check(e["genes"])))
        except ValueError as exc:
            notes.append(f"{robot} seed {e['seed']}: {exc}")
    return initial, checked


def _pictures(robot: str, initial: Any, checked: list) -> list[tuple[str, np.ndarray]]:
    """(label, image) of the hand-designed body and of each checked entry, at one scale."""
    from coevolve.render import render_bodies

    items, labels = [(initial, initial.zeros())], ["hand-designed"]
    for e, body, genes in checked:
        items.append((body, genes))
        seed = "?" if e["seed"] is None else e["seed"]
        labels.append(f"seed {seed} · post-eval {e['post_eval']:.1f}")
    images = render_bodies(items, robot_display(robot).picture)
    return list(zip(labels, images, strict=True))


def changes(robot: str, checked: list) -> pd.DataFrame:
    """One row per checked entry and gene: the best body's value against the hand-designed
    default. `reach` is the change as a share of the gene's reach (default ± delta: -1 its one
    end, 1 the other), so that genes of any unit and range compare; 0 for a gene given no range
    (e.g. `robot.change_rate=0`), which cannot move."""
    rows = []
    for e, body, genes in checked:
        values = body.physical(genes)
        for gene in body.genes:
            value = float(values[gene.name])
            rows.append({"robot": robot, "seed": e["seed"], "post_eval": e["post_eval"],
                         "gene": gene.name, "unit": gene.unit, "default": gene.default,
                         "value": value, "change": value - gene.default,
                         "reach": (value - gene.default) / abs(gene.delta) if gene.delta
                         else 0.0})
    return pd.DataFrame(rows, columns=CHANGE_COLUMNS)


def changes_md(frame: pd.DataFrame, what: str) -> str:
    """Per robot: how far each run's best body moved from the hand-designed one, then each gene
    across the runs (how many moved it up and down, and where it ended)."""
    from .report import md_table

    def pct(x: float) -> str:
        return f"{100 * x:+.0f} %"

    lines = [f"# {what}", "",
             "How far each co-evolving run's best body is from the hand-designed one. *Reach*: a "
             "gene's change as a share of how far it may go (default ± its range: ±100 % is "
             "the range's end), so genes of any unit compare; *value*: the physical trait.", ""]
    for robot, g in frame.groupby("robot", sort=False):
        runs = []
        for seed, r in g.groupby("seed", sort=True):
            top = r.loc[r["reach"].abs().idxmax()]
            runs.append({"seed": int(seed), "post-eval": f"{r['post_eval'].iloc[0]:.1f}",
                         "mean unsigned reach": f"{100 * r['reach'].abs().mean():.0f} %",
                         "largest change": f"{top['gene']} {top['value']:.4g} {top['unit']} "
                         f"(default {top['default']:.4g}, {pct(top['reach'])})"})
        genes = []
        for name, r in g.groupby("gene", sort=False):
            genes.append({"gene": name, "unit": r["unit"].iloc[0],
                          "default": f"{r['default'].iloc[0]:.4g}",
                          "runs up / down": f"{int((r['change'] > 0).sum())} / "
                          f"{int((r['change'] < 0).sum())}",
                          "median value": f"{r['value'].median():.4g}",
                          "value range": f"{r['value'].min():.4g} – {r['value'].max():.4g}",
                          "median reach": pct(r["reach"].median())})
        lines += [f"**{robot_label(robot)}** ({len(runs)} co-evolving runs)", "",
                  md_table(pd.DataFrame(runs)), "", md_table(pd.DataFrame(genes)), ""]
    return "\n".join(lines)


def _font(points: float):
    """Matplotlib's own sans-serif (DejaVu Sans) at `points` for the figures' DPI."""
    from PIL import ImageFont

    size = max(8, round(points / 72.0 * DPI))
    try:
        import matplotlib

        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" /
                                      "DejaVuSans.ttf"), size)
    except OSError:  # pragma: no cover - matplotlib always ships it
        return ImageFont.load_default()


def _lines(label: str, font, width: int) -> list[str]:
    """The label on one line, or split at " · " when it is wider than the picture."""
    if font.getlength(label) <= width or " · " not in label:
        return [label]
    return label.split(" · ")


def sheet(blocks: list[tuple[str, list[tuple[str, np.ndarray]]]], width: int = WIDTH):
    """One image: per block a title, then its pictures tiled in rows `width` pixels wide, each
    under its label."""
    from PIL import Image, ImageDraw

    title_font, label_font = _font(TITLE_POINTS), _font(LABEL_POINTS)
    line = round(label_font.size * 1.25)
    gap = 6
    parts: list[tuple[str, object]] = []
    for title, pictures in blocks:
        h, w = pictures[0][1].shape[:2]
        cols = max(1, min(len(pictures), (width + gap) // (w + gap)))
        wrapped = [_lines(label, label_font, w) for label, _ in pictures]
        band = line * max(len(x) for x in wrapped) + 4
        rows = math.ceil(len(pictures) / cols)
        cell_h, cell_w = band + h + gap, w + gap
        block = Image.new("RGB", (max(width, cols * cell_w - gap), rows * cell_h), "white")
        draw = ImageDraw.Draw(block)
        left = max(0, (block.width - (cols * cell_w - gap)) // 2)
        for i, ((_, image), text) in enumerate(zip(pictures, wrapped, strict=True)):
            r, c = divmod(i, cols)
            x, y = left + c * cell_w, r * cell_h
            block.paste(Image.fromarray(image), (x, y + band))
            for k, t in enumerate(text):
                draw.text((x + w / 2.0, y + band - 2 - (len(text) - 1 - k) * line), t,
                          fill="black", font=label_font, anchor="md")
        parts.append((title, block))
    title_h = round(title_font.size * 1.8)
    total_w = max(block.width for _, block in parts)
    out = Image.new("RGB", (total_w, sum(title_h + block.height for _, block in parts)), "white")
    draw = ImageDraw.Draw(out)
    y = 0
    for title, block in parts:
        draw.text((total_w / 2.0, y + title_h / 2.0), title, fill="black", font=title_font,
                  anchor="mm")
        out.paste(block, ((total_w - block.width) // 2, y + title_h))
        y += title_h + block.height
    return out


def body_figure(ctx: Context, out: Path, *, key: str, title: str, robots: list[str],
                what: str, nobody: str) -> FigureResult:
    """One block per robot of `robots` with co-evolved bodies: the hand-designed body, then one
    per run. A robot whose bodies cannot be drawn (e.g. a plugin's that `coevolve.body` does
    not know) is a note, not a failed figure. `nobody`: why there is no figure when `robots`
    is empty.

    Drawn straight into pixels (the pictures are pixels already): PNG at the figures' 200 dpi,
    and the same image as PDF."""
    notes: list[str] = []
    result = FigureResult(key=key, title=title)
    if not robots:
        result.missing = nobody
        return result
    blocks, reasons, counts, tables = [], [], [], []
    for robot in robots:
        entries = _entries(ctx, robot, notes)
        if not entries:
            reasons.append(f"{robot}: {_why_none(ctx, robot)}")
            continue
        try:
            initial, checked = _checked(robot, entries, notes)
            pictures = _pictures(robot, initial, checked)
        except (ValueError, RuntimeError) as exc:  # an unknown body, or coevolve.render's error
            reasons.append(f"{robot}: its bodies cannot be drawn ({exc})")
            continue
        blocks.append((f"{robot_label(robot)} (co-evolving, n = {len(entries)})", pictures))
        counts.append(f"{robot} n = {len(entries)}")
        tables.append(changes(robot, checked))
    result.notes = reasons + notes
    if not blocks:
        result.missing = "no co-evolving runs with a best body: " + "; ".join(reasons)
        return result
    image = sheet(blocks)
    out.mkdir(parents=True, exist_ok=True)
    result.paths = [out / f"{key}.png", out / f"{key}.pdf", out / f"{key}_bodies.csv",
                    out / f"{key}_bodies.md"]
    image.save(result.paths[0], dpi=(DPI, DPI), optimize=True)
    # no creation date: the same runs give the same bytes (committed figures change only with data)
    image.save(result.paths[1], "PDF", resolution=DPI, creationDate=None, modDate=None)
    table = pd.concat(tables, ignore_index=True)
    table.to_csv(result.paths[2], index=False)
    result.paths[3].write_text(changes_md(table, f"{title}: how far the bodies moved") + "\n")
    result.caption = (
        f"{what} First picture: the hand-designed body; then the best body of each co-evolving "
        "run (seed, and the post-evaluation of that individual from best.npz), all of a robot "
        f"at one scale, standing as built (torso orange). Runs: {', '.join(counts)}."
    )
    return result


@register_figure
def figure5(ctx: Context, out: Path) -> FigureResult:
    """The best co-evolved bodies of every robot with a hand-designed bauplan."""
    return body_figure(ctx, out, key="figure5", title="Figure 5: co-evolved bodies",
                       robots=figure_robots(ctx, evolved_bauplan=False), nobody=NO_HAND_DESIGNED,
                       what="Bodies of the best co-evolved robots with a hand-designed bauplan.")


@register_figure
def figure7(ctx: Context, out: Path) -> FigureResult:
    """The best co-evolved chains: the bauplans evolution found."""
    return body_figure(ctx, out, key="figure7", title="Figure 7: co-evolved chains",
                       robots=figure_robots(ctx, evolved_bauplan=True), nobody=NO_CHAINS,
                       what="Bodies of the best co-evolved chains: the bauplans evolution "
                       "found from a uniform line of identical elements.")
