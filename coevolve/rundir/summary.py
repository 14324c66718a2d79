"""A run's summary: what its directory says about it, read once through the validating readers.

Every tool that reports on runs starts here and adds only its own rule: `coevolve.status` (a
lock held: running), provenance review (the code a run was resumed under), `analysis.load` (a
milestone; which runs enter the statistics) and tracking (the config as MLflow parameters). So a
run's identity, its state, its flat config and its code versions are worked out one way.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from coevolve.rundir.names import CONFIG, GENERATIONS, PROVENANCE, RunDirError, seed_from_path
from coevolve.rundir.readers import read_config, read_final, read_provenance, resolved_config
from coevolve.rundir.tables import read_generations

FINISHED, FAILED, UNFINISHED = "finished", "failed", "unfinished"
INTERRUPTED = "interrupted"  # recorded by a run a stop signal ended
T = TypeVar("T")


def is_finished(prov: Mapping[str, Any] | None, final: Mapping[str, Any] | None) -> bool:
    """The run-state rule: a run is finished when provenance.json says so and final.json (its
    re-test) is there."""
    return bool(prov) and prov.get("status") == FINISHED and final is not None


def flatten(mapping: Mapping[str, Any], leaf: Callable[[Any], Any] = lambda v: v,
            prefix: str = "") -> dict[str, Any]:
    """A nested config as dotted keys, {"es.sigma": 0.02, ...}; `leaf` turns each value into
    what the caller keeps (JSON text for a table's column, text for an MLflow parameter)."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        if isinstance(value, Mapping):
            out |= flatten(value, leaf, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = leaf(value)
    return out


@dataclass(frozen=True)
class RunSummary:
    """One run as its directory records it. A damaged file is one of `problems` (its reader's
    one line: file, what is wrong, what to do) and reads as absent."""

    path: Path
    robot: str | None
    condition: str | None
    seed: int | None
    budget: int | None  # budget.steps
    provenance: dict[str, Any]  # {} when absent or damaged
    config: dict[str, Any]  # as the run resolved it; {} when there is none
    generations: Any  # generations.csv as a DataFrame, or None
    final: dict[str, Any] | None  # final.json
    problems: tuple[str, ...] = ()
    # where the config, provenance.json and the directory's name disagree on what the run is
    disagreements: tuple[str, ...] = ()

    # --------------------------------------------------------------------------- its state
    @property
    def recorded(self) -> str | None:
        """The status provenance.json records: running, finished, failed, interrupted (None: no
        record)."""
        return self.provenance.get("status")

    @property
    def interruption(self) -> dict[str, Any] | None:
        """The stop signal that ended the run last, as recorded (signal, steps_done, requeued,
        ...), while the run is interrupted (None otherwise: a SIGKILL records nothing)."""
        stops = self.provenance.get("interruptions") or []
        return stops[-1] if self.recorded == INTERRUPTED and stops else None

    @property
    def stopped(self) -> str | None:
        """The interruption in words: 'SIGTERM at 1,234 steps' (', requeued' when the job
        system put the job back in its queue)."""
        last = self.interruption
        if last is None:
            return None
        requeued = ", requeued" if last.get("requeued") else ""
        return f"{last.get('signal')} at {last.get('steps_done') or 0:,} steps{requeued}"

    @property
    def state(self) -> str:
        """FINISHED when provenance.json says so and final.json is there; FAILED when it says
        failed; else UNFINISHED (running, stopped, or said finished without its re-test)."""
        if is_finished(self.provenance, self.final):
            return FINISHED
        return FAILED if self.recorded == FAILED else UNFINISHED

    @property
    def error(self) -> str | None:
        """A failed run's error, as recorded."""
        if self.state != FAILED:
            return None
        return str(self.provenance.get("error") or "unknown error (no message recorded)")

    @property
    def reason(self) -> str | None:
        """Why the run is not finished, in a few words (None when it is)."""
        if self.state == FAILED:
            return f"failed: {self.error}"
        if self.state == FINISHED:
            return None
        if not self.provenance:
            return "no provenance.json"
        if self.recorded == FINISHED:
            return "provenance says finished but final.json is missing"
        return self.progress

    @property
    def progress(self) -> str:
        """Where the run stands, in words: "status 'running', 963,133 of 5,000,000 steps"."""
        done = "?" if self.steps_done is None else f"{self.steps_done:,}"
        budget = "?" if self.budget is None else f"{self.budget:,}"
        return f"status {self.recorded!r}, {done} of {budget} steps"

    @property
    def steps_done(self) -> int | None:
        """How far the run has got: its last generation row's steps. provenance.json's
        steps_done is written only when the run starts, stops or finishes, so while a run runs
        (or after a SIGKILL) it still says where it stood then; it is the answer only for a run
        without rows (None: neither)."""
        steps = self.last.get("steps", self.provenance.get("steps_done"))
        return None if steps is None else int(steps)

    @property
    def last(self) -> dict[str, Any]:
        """generations.csv's last row ({} when there is none)."""
        gens = self.generations
        return {} if gens is None or not len(gens) else gens.iloc[-1].to_dict()

    @property
    def flat_config(self) -> dict[str, Any]:
        return flatten(self.config)

    # ------------------------------------------------------------------- its code versions
    @property
    def starts(self) -> tuple[dict[str, Any], ...]:
        """The git state ({"commit", "dirty"}) the run started under, then each resume's."""
        resumes = self.provenance.get("resumes") or []
        return tuple(g or {} for g in [self.provenance.get("git"),
                                       *(r.get("git") for r in resumes)])

    @property
    def commit(self) -> str | None:
        """The commit the run started under."""
        return self.starts[0].get("commit")

    @property
    def dirty(self) -> bool | None:
        """Whether it started from a work tree with uncommitted changes."""
        return self.starts[0].get("dirty")

    @property
    def commits(self) -> tuple[str | None, ...]:
        """Every commit the run computed under, the first one first, each once."""
        return tuple(dict.fromkeys(g.get("commit") for g in self.starts))


def config_value(value: Any) -> str:
    """A flattened config value as runs are compared by it (key order in a mapping, as a
    YAML or JSON file happened to write it, is no difference)."""
    return json.dumps(value, sort_keys=True, default=repr)


def differing_keys(configs: Iterable[Mapping[str, Any]]) -> dict[str, list[Any]]:
    """The keys of flattened `configs` whose values are not all one -> every config's value, in
    order. A key a config lacks reads as None: a field added later with a None default (as
    robot.options was) is not another experiment."""
    configs = list(configs)
    keys = sorted({k for c in configs for k in c})
    return {k: [c.get(k) for c in configs] for k in keys
            if len({config_value(c.get(k)) for c in configs}) > 1}


def versions_warning(commits: Iterable[str | None]) -> str | None:
    """'runs come from 2 code versions (abc1234567 ×3, def1234567 ×1)', when `commits` (one per
    run, or one per run and commit it computed under) are not all one; None when they are."""
    counts = Counter(c[:10] if isinstance(c, str) else "unknown" for c in commits)
    if len(counts) < 2:
        return None
    shown = ", ".join(f"{c} ×{n}" for c, n in counts.most_common())
    return f"runs come from {len(counts)} code versions ({shown})"


def identity_disagreements(run_dir: Path, config: dict[str, Any] | None,
                           prov: dict[str, Any] | None) -> list[str]:
    """Where the robot, condition or seed of `.hydra/config.yaml`, provenance.json and the
    directory's name (`<robot>/<condition>/seed_<seed>`) disagree."""
    from coevolve.robots import ROBOTS

    path = Path(run_dir).absolute()
    said: dict[str, dict[str, Any]] = {"robot": {}, "condition": {}, "seed": {}}
    if config:
        said["robot"][CONFIG] = (config.get("robot") or {}).get("name")
        said["condition"][CONFIG] = (config.get("condition") or {}).get("name")
        said["seed"][CONFIG] = config.get("seed")
    if prov:
        for key in said:
            said[key][PROVENANCE] = prov.get(key)
    seed = seed_from_path(path)
    if seed is not None:
        said["seed"]["its directory name"] = seed
        if path.parent.parent.name in ROBOTS:  # the sweep layout names all three
            said["condition"]["its directory name"] = path.parent.name
            said["robot"]["its directory name"] = path.parent.parent.name
    out = []
    for key, sources in said.items():
        by_value: dict[str, list[str]] = {}
        for where, v in sources.items():
            if v is not None:
                by_value.setdefault(str(v), []).append(where)
        if len(by_value) > 1:
            out.append(f"{key} " + ", ".join(f"{v} in {' and '.join(w)}"
                                             for v, w in by_value.items()))
    return out


def _said(config: dict[str, Any], keys: tuple[str, ...], prov: dict[str, Any], name: str,
          otherwise: Any = None) -> Any:
    """A value as the config says it, else as provenance.json does, else `otherwise`."""
    node: Any = config
    for key in keys:
        if not isinstance(node, dict) or key not in node:
            return prov.get(name, otherwise)
        node = node[key]
    return node


def reading(path: Path, problems: list[str]) -> Callable[[Callable[[Path], T]], T | None]:
    """A reader of the run at `path` that notes a damaged file in `problems` and gives None."""
    def read(reader: Callable[[Path], T]) -> T | None:
        try:
            return reader(path)
        except RunDirError as err:
            problems.append(str(err))
            return None
    return read


def run_summary(run_dir: str | Path) -> RunSummary:
    """The summary of the run in `run_dir` (see `RunSummary`); never raises for a damaged
    file, which becomes one of its problems."""
    path = Path(run_dir)
    problems: list[str] = []
    read = reading(path, problems)
    prov = read(read_provenance) or {}
    saved = read(read_config)
    config = resolved_config(prov, saved) or {}
    final = read(read_final)
    gens = read(read_generations)
    if gens is not None and "best_post_eval" not in gens.columns:
        problems.append(f"{path / GENERATIONS}: has no column best_post_eval")
    robot = _said(config, ("robot", "name"), prov, "robot")
    condition = _said(config, ("condition", "name"), prov, "condition")
    seed = _said(config, ("seed",), prov, "seed", seed_from_path(path))
    budget = _said(config, ("budget", "steps"), prov, "budget_steps")
    return RunSummary(
        path=path, robot=None if robot is None else str(robot),
        condition=None if condition is None else str(condition),
        seed=None if seed is None else int(seed), budget=None if budget is None else int(budget),
        provenance=prov, config=config, generations=gens, final=final,
        problems=tuple(problems),
        disagreements=tuple(identity_disagreements(path, saved, prov)))


__all__ = ["FAILED", "FINISHED", "INTERRUPTED", "UNFINISHED", "RunSummary", "config_value",
           "differing_keys", "flatten", "identity_disagreements", "is_finished", "reading",
           "run_summary", "versions_warning"]
