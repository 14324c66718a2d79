"""Print a robot's body genes: `python -m coevolve.body walker [--genes 0.1,0,...] [--mjcf]`."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from coevolve.body import SQUASHES
from coevolve.robots import make_body, names


def table(robot: str, squash: str = "tanh", genes: np.ndarray | None = None) -> str:
    body = make_body(robot, squash)
    values = body.physical(genes if genes is not None else body.zeros())
    rows = [f"| # | gene | default | min | max | unit |{' value |' if genes is not None else ''}",
            f"|---|---|---|---|---|---|{'---|' if genes is not None else ''}"]
    for i, g in enumerate(body.genes):
        value = f" {values[g.name]:.4g} |" if genes is not None else ""
        rows.append(f"| {i} | {g.name} | {g.default:.4g} | {g.low:.4g} | {g.high:.4g} | "
                    f"{g.unit} |{value}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coevolve.body", description=__doc__)
    parser.add_argument("robot", choices=names())
    parser.add_argument("--squash", choices=SQUASHES, default="tanh")
    parser.add_argument("--genes", help="comma-separated raw genes (default: all zeros)")
    parser.add_argument("--mjcf", action="store_true", help="print the MJCF instead")
    args = parser.parse_args(argv)
    genes = None
    if args.genes:
        try:
            genes = np.array([float(x) for x in args.genes.split(",")])
            make_body(args.robot, args.squash).check(genes)
        except ValueError as err:
            print(f"--genes: {err}", file=sys.stderr)
            return 2
    if args.mjcf:
        body = make_body(args.robot, args.squash)
        print(body.mjcf(genes if genes is not None else body.zeros()), end="")
    else:
        print(table(args.robot, args.squash, genes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
