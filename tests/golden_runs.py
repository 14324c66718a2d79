"""Golden runs: what every robot × condition computed at commit 08eadad (before the speed work of
issue 12), so that any faster path can be shown to compute the same bytes.

A golden file holds a small run's results: the result columns of generations.csv (the wall-clock
ones aside), variation.csv, final.json and best_body.json as parsed values (a float read back
from JSON or CSV text is the same double), and a SHA-256 of every best.npz array's bytes (the
.npz zip itself stamps the time it was written). Columns or keys that later code adds are not
compared; every recorded one must match exactly.

Record again only on purpose (a deliberate change of results, said in its commit):
`python tests/golden_runs.py` (from the repository root) rewrites tests/golden/.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from helpers import (
    WALL_CLOCK,
    load_json,
    load_npz,
    output,
    quick_overrides,
    read_table,
    run_cli,
)

GOLDEN = Path(__file__).resolve().parent / "golden"
ROBOTS = ("walker", "cheetah", "chain7", "chain13")
CONDITIONS = ("coevolving", "fixed", "pre_evolved")  # pre_evolved takes the coevolving body
# a few generations each; 20 % of episodes feed the normaliser and a variation row every 1000
# steps, so those paths are in the numbers too
COMMON = ("seed=1", "run.variation_every=1000", "brain.normaliser_fraction=0.2",
          "es.decay=l1")  # recorded under L1, the default then (docs/fidelity.md E1)
BUDGET = {"walker": 3000, "cheetah": 3000, "chain7": 2000, "chain13": 2000}


def overrides(robot: str, condition: str, source: Path | None = None,
              workers: int = 1) -> list[str]:
    """The command line of the golden run of `robot` × `condition` (pre_evolved: from `source`,
    the co-evolving golden run's directory)."""
    out = [f"robot={robot}", f"condition={condition}", f"budget.steps={BUDGET[robot]}",
           *COMMON, *quick_overrides(robot), f"evaluation.workers={workers}"]
    if condition == "pre_evolved":
        assert source is not None, "a pre_evolved golden run needs its co-evolving source"
        out.append(f"condition.source={source}")
    return out


def run(run_dir: Path, robot: str, condition: str, source: Path | None = None,
        workers: int = 1) -> Path:
    """The golden run through the real command line, into `run_dir`."""
    done = run_cli(run_dir, overrides(robot, condition, source, workers), timeout=300.0)
    assert done.returncode == 0, output(done)[-3000:]
    return run_dir


def _array_digest(array: Any) -> dict[str, Any]:
    return {"dtype": str(array.dtype), "shape": list(array.shape),
            "sha256": hashlib.sha256(array.tobytes()).hexdigest()}


def summary(run_dir: Path) -> dict[str, Any]:
    """Everything a run computes, in the form the golden files keep."""
    run_dir = Path(run_dir)
    columns, rows = read_table(run_dir / "generations.csv")
    kept = [c for c in columns if c not in WALL_CLOCK]
    _, variation = read_table(run_dir / "variation.csv")
    return {
        "generations": [{c: r[c] for c in kept} for r in rows],
        "variation": variation,
        "final": load_json(run_dir / "final.json"),
        "best_body": load_json(run_dir / "best_body.json"),
        "best_npz": {k: _array_digest(v) for k, v in load_npz(run_dir / "best.npz").items()},
    }


def path(robot: str, condition: str) -> Path:
    return GOLDEN / f"{robot}_{condition}.json"


def load(robot: str, condition: str) -> dict[str, Any]:
    return json.loads(path(robot, condition).read_text())


def differences(golden: dict[str, Any], got: dict[str, Any]) -> list[str]:
    """Where `got` differs from `golden`, on every value `golden` records (empty: identical)."""
    out: list[str] = []
    for part in ("generations", "variation"):
        want, have = golden[part], got[part]
        if len(want) != len(have):
            out.append(f"{part}: {len(have)} rows, golden {len(want)}")
            continue
        for i, (w, h) in enumerate(zip(want, have, strict=True)):
            bad = [f"{k}={h.get(k)!r} (golden {v!r})" for k, v in w.items() if h.get(k) != v]
            if bad:
                out.append(f"{part} row {i + 1}: " + ", ".join(bad))
    for part in ("final", "best_body", "best_npz"):
        out += [f"{part}[{k!r}] = {got[part].get(k)!r} (golden {v!r})"
                for k, v in golden[part].items() if got[part].get(k) != v]
    return out


def record(work: Path) -> None:
    """Run every golden run in `work` and write its file under tests/golden/."""
    GOLDEN.mkdir(exist_ok=True)
    for robot in ROBOTS:
        source = run(work / robot / "coevolving", robot, "coevolving")
        for condition in CONDITIONS:
            run_dir = source if condition == "coevolving" else run(
                work / robot / condition, robot, condition, source)
            golden = {"commit": "08eadad", "overrides": overrides(robot, condition, Path("<src>"))
                      if condition == "pre_evolved" else overrides(robot, condition),
                      **summary(run_dir)}
            path(robot, condition).write_text(json.dumps(golden, indent=1) + "\n")
            print(f"recorded {path(robot, condition).name}: "
                  f"{len(golden['generations'])} generations")


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory(prefix="golden-") as tmp:
        record(Path(tmp))
