"""The run layer: a composed config and a run directory in, one evolutionary run out.

It decides whether a run is new, to be resumed or already finished; refuses to touch a run
directory that holds a different experiment; resolves the pre-evolved body; and keeps
provenance.json up to date (running -> finished, or failed with the error).
"""

from __future__ import annotations

import contextlib
import logging
import socket
from pathlib import Path
from typing import Any

from hydra.errors import CompactHydraException
from omegaconf import DictConfig, OmegaConf

from coevolve import lock, numerics, provenance, rundir, tracking
from coevolve.config import NON_RESULT_KEYS, ConfigError, plain, settings_from, validate
from coevolve.evolution import conditions
from coevolve.evolution.engine import Evolution
from coevolve.evolution.evaluation import WorkerError
from coevolve.records import RunRecorder
from coevolve.robots import PAPER_BODY_KEYS
from coevolve.rundir import HydraRecord, RunDirError, WriteError
from coevolve.stopping import Interrupted

log = logging.getLogger("coevolve")


class RunError(CompactHydraException, RuntimeError):
    """A run that cannot start as asked (bad source, a directory holding another experiment);
    Hydra prints just the message."""


class RunElsewhere(RunError):
    """Another process runs this run now (its lock is held): not a failure of this command, and
    said as such (a sweep counts it apart; exit code 3)."""

    def __init__(self, busy: lock.Busy) -> None:
        super().__init__(str(busy))
        self.holder = busy.holder


# --------------------------------------------------------------------------- config -> settings
# ------------------------------------------------------------------------------- pre-evolved
def source_dir(cfg: dict[str, Any]) -> tuple[Path, str] | None:
    """The pre-evolved source run directory, and how the config named it (for messages)."""
    cond = cfg["condition"]
    if cond["source"] is not None:
        return Path(cond["source"]), f"condition.source={cond['source']}"
    if cond["source_sweep"] is not None:
        source_condition = conditions.condition(cond["name"]).source
        path = (Path(cond["source_sweep"]) / cfg["robot"]["name"] / str(source_condition)
                / f"seed_{cfg['seed']}")
        return path, f"condition.source_sweep={cond['source_sweep']} ({path})"
    return None


def load_source(path: Path, cfg: dict[str, Any], where: str | None = None) -> dict[str, Any]:
    """The body of a finished run of the same robot and of the condition this run's takes its
    body from (pre_evolved: co-evolving), squashed as it was there."""
    robot = cfg["robot"]["name"]
    where = where or f"condition.source={path}"
    if not path.is_dir():
        raise RunError(f"{where}: no such run directory")
    prov = rundir.read_provenance(path)
    if prov is None:
        raise RunError(f"{where}: not a coevolve run (no provenance.json)")
    if prov.get("robot") != robot:
        raise RunError(f"{where} is a {prov.get('robot')} run; this run's robot is {robot}")
    cond = conditions.condition(cfg["condition"]["name"])
    if prov.get("condition") != cond.source:
        wanted = conditions.condition(str(cond.source)).label
        raise RunError(f"{where} is a {prov.get('condition')} run; {cond.name} needs a "
                       f"{wanted} run")
    if not rundir.is_finished(prov, rundir.read_final(path)):
        raise RunError(f"{where} is not finished (status: {prov.get('status')}); finish it "
                       "first (re-run its command to resume it)")
    body, best = rundir.read_best_body(path), rundir.read_best(path)
    if body is None or best is None:
        raise RunError(f"{where} is finished but has no {rundir.BEST_BODY} or {rundir.BEST}")
    genes = best["body_genes"].tolist()
    src_robot = (prov.get("config") or {}).get("robot", {})
    for key in (*PAPER_BODY_KEYS, "options"):  # what builds the bodies
        if src_robot.get(key) != cfg["robot"].get(key):
            raise RunError(f"{where} built its bodies with robot.{key}={src_robot.get(key)}; "
                           f"this run has robot.{key}={cfg['robot'].get(key)}")
    return {"dir": str(path.resolve()), "genes": genes, "squash": body["squash"],
            "physical": body["physical"], "commit": (prov.get("git") or {}).get("commit")}


# what a pre-evolved run keeps of its source in provenance.json: the body itself included
SOURCE_KEYS = ("dir", "commit", "squash", "genes")


def frozen_body(cfg: dict[str, Any], prov: dict[str, Any]) -> dict[str, Any] | None:
    """A pre-evolved run's body: read from its source when the run starts, then kept in the
    run's provenance.json, so a resumed or extended run keeps the body it started with (a source
    extended since has another best body) and no longer needs its source. A run recorded before
    the body was kept reads it from its source, as it did, and keeps it from then on."""
    found = source_dir(cfg)
    if found is None:
        return None
    kept = prov.get("source") or {}
    if kept.get("genes") is not None:
        return kept
    return load_source(found[0], cfg, found[1])


# ---------------------------------------------------------------------------------- the run
# how far a run goes, not what it computes: a larger budget extends the same run
BUDGET_KEYS = ("budget.steps", "budget.name")


def _differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    keys = sorted(set(old) | set(new))
    out = []
    for k in keys:
        key = f"{prefix}{k}"
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, key + ".")
        elif a != b and key not in NON_RESULT_KEYS + BUDGET_KEYS:
            out.append(f"{key}: {a!r} -> {b!r}")
    return out


def _budget_rule(run_dir: Path, prov: dict[str, Any], budget: int) -> str:
    """What `budget` means for the run in `run_dir`: "same" (the budget it has), "done" (it is
    finished and a run to `budget` ends at its last generation too), "extend" (its budget
    changes and it goes on). Refused when a run to `budget` would have stopped before the last
    generation it has already done."""
    steps = rundir.steps_done(run_dir)
    reached = steps[-2] if len(steps) > 1 else 0  # a run to more than this ends at steps[-1]
    recorded = prov.get("budget_steps")
    if budget <= reached and budget != recorded:
        raise RunError(f"budget.steps={budget} is below the {reached} steps {run_dir} had done "
                       f"before its last generation (its budget: {recorded}); a run's budget "
                       "can only grow. Choose another directory for a shorter run "
                       "(hydra.run.dir=... or hydra.sweep.dir=...).")
    if budget == recorded:
        return "same"
    if rundir.is_finished(prov, rundir.read_final(run_dir)) and steps and budget <= steps[-1]:
        return "done"
    return "extend"


def _record_of(prov: dict[str, Any], invocation: HydraRecord | None) -> HydraRecord:
    """The .hydra/ record of a resumed run: its own config and overrides (from provenance.json,
    the budget as extended), with this invocation's hydra.yaml."""
    return HydraRecord(OmegaConf.to_yaml(OmegaConf.create(prov["config"])),
                       OmegaConf.to_yaml(OmegaConf.create(prov.get("overrides") or [])),
                       invocation.hydra if invocation is not None else None)


def _nothing_computed(run_dir: Path, prov: dict[str, Any]) -> bool:
    """A previous attempt that failed before its first generation (say, a missing pre-evolved
    source): it holds no results, so a corrected config may start there afresh."""
    return (prov.get("status") == "failed" and not prov.get("steps_done")
            and not rundir.has_checkpoint(run_dir) and _steps_done(run_dir) == 0)


def run(cfg: DictConfig, run_dir: Path, overrides: list[str] | None = None,
        hydra: HydraRecord | None = None) -> dict[str, Any]:
    """Run (or resume, or recognise as finished) the run of `cfg` in `run_dir`.

    `hydra`: this invocation's .hydra/ record, when Hydra runs it (`python -m coevolve`); it is
    written, and the job's log file opened, only once the directory is known to be this run's.
    Returns a summary: {"status": "finished" | "already finished", "started_as": "new" |
    "resumed" | "extended" | None, "final": {...}}.
    """
    run_dir = Path(run_dir)
    validate(cfg)
    resolved = plain(cfg)
    try:
        return _decide(resolved, run_dir, list(overrides or []), hydra)
    except (RunDirError, WorkerError) as err:  # a damaged file, workers that cannot run: one line
        raise RunError(str(err)) from None
    except WriteError as err:
        raise RunError(f"{err}; free space (or make it writable), then run the same command "
                       "again: it resumes from the run's last checkpoint") from None


def _decide(resolved: dict[str, Any], run_dir: Path, overrides: list[str],
            hydra: HydraRecord | None) -> dict[str, Any]:
    """New, resumed, extended, already finished or refused; nothing is written to a directory
    before it is known to be this run's."""
    prov = rundir.read_provenance(run_dir) if run_dir.is_dir() else None
    if prov is not None and _nothing_computed(run_dir, prov):
        log.info("%s: its last attempt failed before computing anything (%s); starting afresh",
                 run_dir, prov.get("error"))
        prov = None
    if prov is not None:
        diffs = _differences(rundir.resolved_config(prov, None) or {}, resolved)
        if diffs:
            raise RunError(f"{run_dir} holds another experiment; not touching it. Differences: "
                           + "; ".join(diffs) + ". Choose another directory "
                           "(hydra.run.dir=... or hydra.sweep.dir=...).")
        budget = _budget_rule(run_dir, prov, resolved["budget"]["steps"])
        final = rundir.read_final(run_dir)
        if budget != "extend" and rundir.is_finished(prov, final):
            log.info("%s is already finished (%s steps); nothing to do", run_dir,
                     prov.get("steps_done"))
            return {"status": "already finished", "started_as": None, "final": final}
    blocked = rundir.unwritable(run_dir)
    if blocked is not None:
        raise RunError(rundir.unwritable_message(run_dir, blocked))
    with rundir.writing(run_dir):
        run_dir.mkdir(parents=True, exist_ok=True)
    try:
        with lock.holding(run_dir):  # Busy comes only from here: one run per directory
            if prov is None and hydra is not None:
                rundir.write_hydra_record(run_dir, hydra)
            log_file = (rundir.job_log(run_dir) if hydra is not None
                        else contextlib.nullcontext())
            with log_file:
                return _run(resolved, run_dir, prov, overrides, hydra)
    except lock.Busy as busy:
        raise RunElsewhere(busy) from None


def _run(resolved: dict[str, Any], run_dir: Path, prov: dict[str, Any] | None,
         overrides: list[str], hydra: HydraRecord | None) -> dict[str, Any]:
    started_as = "new" if prov is None else "resumed"
    computes_with = numerics.state()
    for problem in numerics.problems(computes_with):
        log.warning("results of this run may depend on this CPU: %s", problem)
    if prov is not None and prov.get("numerics") is not None:
        changed = numerics.differences(prov["numerics"], computes_with)
        if changed:
            log.warning("%s resumes with other numerics than it started with, so its next rows "
                        "may differ from an uninterrupted run's: %s", run_dir, "; ".join(changed))
    if prov is None:
        prov = {"status": "running", "error": None, "robot": resolved["robot"]["name"],
                "condition": resolved["condition"]["name"], "seed": resolved["seed"],
                "budget_steps": resolved["budget"]["steps"], "steps_done": 0,
                "git": provenance.git_state(), "packages": provenance.packages(),
                **provenance.machine(), "numerics": computes_with,
                "started": provenance.now(), "ended": None,
                "config": resolved, "overrides": overrides, "resumes": [], "source": None}
    else:
        budget = resolved["budget"]["steps"]
        if _budget_rule(run_dir, prov, budget) == "extend":
            if prov.get("status") == "finished":
                started_as = "extended"
            log.info("%s: budget %s -> %d steps (%d done)", run_dir, prov.get("budget_steps"),
                     budget, _steps_done(run_dir))
            prov["extensions"] = [*prov.get("extensions", []), {
                "at": provenance.now(), "from_budget": prov.get("budget_steps"),
                "to_budget": budget, "steps_done": _steps_done(run_dir),
                "was_finished": prov.get("status") == "finished", "git": provenance.git_state()}]
            prov["budget_steps"] = budget
            prov["config"] = {**prov["config"], "budget": resolved["budget"]}
            RunRecorder.supersede_final_in(run_dir)  # the run goes on past its old end
        prov["resumes"] = [*prov.get("resumes", []), {
            "at": provenance.now(), "git": provenance.git_state(), **provenance.machine(),
            "numerics": computes_with, "overrides": overrides}]
        prov |= {"status": "running", "error": None, "ended": None}
        has_record = hydra is not None or (run_dir / rundir.HYDRA_DIR).is_dir()
        if has_record and prov.get("config") is not None:
            rundir.write_hydra_record(run_dir, _record_of(prov, hydra))
        if not rundir.has_checkpoint(run_dir) and _steps_done(run_dir):
            log.warning("%s has rows but no checkpoint: computing it again from its first "
                        "generation (to the same rows)", run_dir)
    log.info("run directory: %s (%s run)", run_dir.absolute(), started_as)
    rundir.write_provenance(run_dir, prov)
    evolution: Evolution | None = None
    try:
        # inside the try: a bad pre-evolved source marks this run failed, named in the summary
        source = frozen_body(resolved, prov)
        if source is not None:
            prov["source"] = {k: source[k] for k in SOURCE_KEYS}
            rundir.write_provenance(run_dir, prov)
            if source["squash"] != resolved["body"]["squash"]:
                log.info("the body is squashed with %s, as in its source %s (body.squash=%s "
                         "does not apply to a pre-evolved body)", source["squash"],
                         source["dir"], resolved["body"]["squash"])
        settings = settings_from(resolved, source)
        recorder = RunRecorder(run_dir, settings.robot, settings.squash,
                               dict(settings.body_options))
        with tracking.tracked(resolved, run_dir, recorder) as recorder:  # logger=none: as it is
            evolution = Evolution(settings, run_dir, recorder)
            final = evolution.run()
        if final is None:  # the checkpoint says finished: killed before provenance said so,
            # or back at a budget it had finished when an extension began
            final = rundir.read_final(run_dir) or RunRecorder.reinstate_final_in(
                run_dir, resolved["budget"]["steps"], _steps_done(run_dir))
            if final is None:
                raise RunError(f"{run_dir}: checkpoint says finished but final.json is missing "
                               f"(nor has {rundir.FINAL_HISTORY} a re-test of this budget); "
                               "restore final.json from a copy")
    except Interrupted as stop:
        _record(run_dir, prov | _interrupted(run_dir, prov, stop, evolution))
        raise
    except BaseException as err:
        error = f"{type(err).__name__}: {err}"
        if not isinstance(err, Exception):  # SystemExit, or a KeyboardInterrupt from elsewhere
            error = f"stopped ({error}); the same command resumes it"
        try:
            steps = _steps_done(run_dir)
        except RunDirError:  # the damaged rows are the error itself
            steps = prov.get("steps_done")
        _record(run_dir, prov | {"status": "failed", "error": error, "ended": provenance.now(),
                                 "steps_done": steps})
        raise
    prov |= {"status": "finished", "ended": provenance.now(), "steps_done": final["steps"]}
    rundir.write_provenance(run_dir, prov)
    return {"status": "finished", "started_as": started_as, "final": final}


def _interrupted(run_dir: Path, prov: dict[str, Any], stop: Interrupted,
                 evolution: Evolution | None) -> dict[str, Any]:
    """provenance.json's record of a run a stop signal ended: where it continues from (its
    checkpoint's generation and steps), and the one line saying how."""
    kept = evolution.kept if evolution is not None else None
    if kept is None:  # stopped before its checkpoint was read or its first generation was kept
        kept = (None, prov.get("steps_done") or 0)
    at = provenance.now()
    stopped = {"at": at, "signal": stop.signal_name, "requeued": stop.requeued,
               "generation": kept[0], "steps_done": kept[1], "host": socket.gethostname()}
    how = ("the job was requeued: it continues from there when it starts again"
           if stop.requeued else "the same command continues it")
    where = (f"at generation {kept[0]}, {kept[1]} steps (its checkpoint)"
             if kept[0] is not None else f"at {kept[1]} steps" if kept[1]
             else "before its first generation")
    log.warning("%s: interrupted by %s %s; %s", run_dir, stop.signal_name, where, how)
    return {"status": "interrupted", "error": None, "ended": at, "steps_done": kept[1],
            "interruptions": [*prov.get("interruptions", []), stopped]}


def _record(run_dir: Path, prov: dict[str, Any]) -> None:
    """The run's end in provenance.json, on the way out of a run that did not finish."""
    try:
        rundir.write_provenance(run_dir, prov)
    except WriteError as also:  # the disk is full: the first error is the one to say
        log.warning("%s, so it still says the run is running (the same command resumes "
                    "it)", also)


def _steps_done(run_dir: Path) -> int:
    steps = rundir.steps_done(run_dir)
    return steps[-1] if steps else 0


__all__ = ["ConfigError", "RunElsewhere", "RunError", "load_source", "run"]
