"""`python -m analysis <sweep dir> [...] --out figures`: the paper's statistics, figures, report."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from coevolve import numerics

from .context import Options
from .load import parse_seeds


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m analysis",
        description="Turn sweeps (run directories, see docs/run-directory.md) into the paper's "
        "figures (PNG + PDF), statistics tables (CSV + Markdown) and report.md.",
    )
    p.add_argument("dirs", nargs="+", metavar="SWEEP_DIR",
                   help="directories searched recursively for runs")
    p.add_argument("--out", default="figures", help="output directory (default: %(default)s)")
    p.add_argument("--include-unfinished", action="store_true",
                   help="also use unfinished and failed runs in statistics and figures")
    p.add_argument("--resamples", type=int, default=Options.resamples,
                   help="bootstrap resamples for the final-performance CIs (default: %(default)s)")
    p.add_argument("--curve-resamples", type=int, default=Options.curve_resamples,
                   help="bootstrap resamples per grid point of the curves (default: %(default)s)")
    p.add_argument("--seed", type=int, default=Options.seed,
                   help="seed of every bootstrap (default: %(default)s)")
    p.add_argument("--grid-points", type=int, default=Options.grid_points,
                   help="points of the common step grid per robot (default: %(default)s)")
    p.add_argument("--grid-step", type=float, default=None,
                   help="grid spacing in steps (e.g. 1e5); overrides --grid-points")
    p.add_argument("--budget", type=float, default=None, metavar="STEPS",
                   help="a milestone: analyse every run as it stood when it finished this "
                   "budget, also after it was extended (its rows up to then, the re-test made "
                   "then); runs that have not finished it are left out as unfinished")
    p.add_argument("--seeds", type=parse_seeds, default=None, metavar="SEEDS",
                   help="analyse only these seeds, e.g. 0-9 or 0,2,5-7 (default: every seed "
                   "found); the others are listed as excluded")
    p.add_argument("--alpha", type=float, default=Options.alpha,
                   help="significance level after Bonferroni (default: %(default)s)")
    p.add_argument("--compare", type=comparisons, default=None, metavar="A:B,...",
                   help="the comparisons of every robot's Bonferroni family, e.g. "
                   "coevolving:fixed,coevolving:pre_evolved (default: the paper's for its "
                   "robots, from the conditions present; every pair for other robots)")
    return p


def comparisons(text: str) -> tuple[tuple[str, str], ...]:
    """'coevolving:fixed,coevolving:pre_evolved' → (('coevolving', 'fixed'), ...)."""
    pairs = []
    for item in text.split(","):
        a, sep, b = item.strip().partition(":")
        if not sep or not a or not b or ":" in b:
            raise argparse.ArgumentTypeError(
                f"{item.strip()!r} is not a comparison CONDITION:CONDITION (e.g. coevolving:fixed)")
        if a == b:
            raise argparse.ArgumentTypeError(f"{item.strip()!r} compares {a} with itself")
        if (a, b) in pairs or (b, a) in pairs:
            raise argparse.ArgumentTypeError(f"{item.strip()!r} is given twice")
        pairs.append((a, b))
    return tuple(pairs)


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.resamples < 2 or args.curve_resamples < 2:
        print("analysis: --resamples and --curve-resamples must be at least 2", file=sys.stderr)
        return 2
    if args.grid_points < 1 or (args.grid_step is not None and args.grid_step <= 0):
        print("analysis: --grid-points must be >= 1 and --grid-step > 0", file=sys.stderr)
        return 2
    from .pipeline import BadComparison, NoRuns, analyse

    options = Options(
        include_unfinished=args.include_unfinished, resamples=args.resamples,
        curve_resamples=args.curve_resamples, seed=args.seed, grid_points=args.grid_points,
        grid_step=args.grid_step, alpha=args.alpha, budget=args.budget, seeds=args.seeds,
        compare=args.compare,
    )
    try:
        ctx, figures, report = analyse(args.dirs, args.out, options)
    except (FileNotFoundError, BadComparison) as exc:
        print(f"analysis: {exc}", file=sys.stderr)
        return 2
    except NoRuns as exc:
        print(f"analysis: {exc}", file=sys.stderr)
        return 1
    runs, sel = ctx.data.runs, ctx.selection
    print(f"analysis: {len(runs)} runs found, {len(sel.included)} used, "
          f"{len(sel.excluded)} excluded")
    for w in sel.warnings + ctx.data.problems + ctx.not_compared:
        print(f"analysis: warning: {w}", file=sys.stderr)
    for f in figures:
        if f.missing:
            print(f"analysis: {f.title}: not produced ({f.missing})")
        else:
            print(f"analysis: {f.title}: " + ", ".join(str(p) for p in f.paths))
    print(f"analysis: report {report} ({ctx.timings['total_seconds']:.1f} s)")
    return 0


if __name__ == "__main__":
    numerics.ensure_pinned()  # the committed tables reproduce to the last digit on any CPU
    sys.exit(main())
