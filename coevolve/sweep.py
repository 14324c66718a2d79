"""What a sweep ends with: a summary of its runs, naming each failed run and why."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from coevolve import provenance

log = logging.getLogger("coevolve")


def summarise(sweep_dir: Path) -> tuple[str, int]:
    """(a readable summary of the runs under sweep_dir, the number of failed runs)."""
    rows, _, warnings = provenance.review([sweep_dir])
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    lines = [f"sweep {sweep_dir}: {len(rows)} runs: "
             + ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))]
    failed = [r for r in rows if r["status"] == "failed"]
    for r in failed:
        lines.append(f"  FAILED {r['robot']}/{r['condition']}/seed_{r['seed']}: {r['error']}")
    lines += [f"  warning: {w}" for w in warnings]
    return "\n".join(lines), len(failed)


class SweepSummary(Callback):
    """Hydra callback: after a multirun, print the summary; exit 1 if any run failed."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        text, failed = summarise(Path(config.hydra.sweep.dir))
        print(text, flush=True)
        if failed:
            sys.exit(1)
