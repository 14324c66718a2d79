"""Run every benchmark section and write one flat JSON object of named figures (bench.json).

The default run fits in 10 minutes of a 2-core machine (bench_seconds says how long it took);
`--long` adds the figures that take minutes each."""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import platform
import time
from pathlib import Path

from coevolve import numerics

SECTIONS = ("world_bench", "run_bench", "es_bench", "evolution_bench", "analysis_bench",
            "numerics_bench")


def main() -> None:
    numerics.ensure_pinned()  # measure what runs compute with
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke check)")
    parser.add_argument("--long", action="store_true",
                        default=os.environ.get("COEVOLVE_BENCH_LONG", "0") == "1",
                        help="also the figures that take minutes: memory over 100,000 rebuilds, "
                        "chain7's real-run efficiency and episode split, walker runs to 1e6 steps "
                        "on 2 workers (COEVOLVE_BENCH_LONG=1 too)")
    parser.add_argument("--only", nargs="*", choices=SECTIONS, help="run only these sections")
    parser.add_argument("--out", default="bench.json", type=Path)
    args = parser.parse_args()
    figures: dict[str, float | str] = {"machine": platform.platform(), "started": time.ctime()}
    began = time.perf_counter()  # wall seconds of each section and of all: the 10-minute budget
    for name in args.only or SECTIONS:
        try:
            module = importlib.import_module(f"bench.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"bench.{name}":
                raise
            print(f"[{name}] not present, skipped")
            continue
        print(f"== {name}")
        long = {"long": args.long} if "long" in inspect.signature(module.run).parameters else {}
        started = time.perf_counter()
        figures.update(module.run(quick=args.quick, **long))
        figures[f"bench_seconds_{name}"] = round(time.perf_counter() - started, 1)
        print(f"[{name}] {figures[f'bench_seconds_{name}']:.0f} s")
    figures["bench_seconds"] = round(time.perf_counter() - began, 1)
    args.out.write_text(json.dumps(figures, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
