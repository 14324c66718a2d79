"""The single entry point: `coevolve [overrides]` (or `python -m coevolve`) for one run, `-m` for
a sweep.

Repeat a run from its saved config (the same results, in a new directory):

    coevolve --config-dir <run>/.hydra --config-name config hydra.run.dir=<new dir>
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from coevolve import numerics
from coevolve.config import register, typed
from coevolve.stopping import Interrupted, stop_signals

log = logging.getLogger("coevolve")
register()


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> dict | None:
    from coevolve.rundir import HydraRecord
    from coevolve.runner import RunElsewhere, run  # after Hydra: `--help`, `--cfg` stay fast
    from coevolve.sweep import EXIT_ELSEWHERE

    hc = HydraConfig.get()
    # what Hydra itself would write to .hydra/ (hydra.output_subdir=null leaves it to the run)
    record = HydraRecord(OmegaConf.to_yaml(cfg), OmegaConf.to_yaml(hc.overrides.task),
                         OmegaConf.to_yaml(HydraConfig.instance().cfg))
    try:
        with stop_signals():  # in the job's own process too (joblib, submitit)
            return run(typed(cfg), hc.runtime.output_dir, list(hc.overrides.task), record)
    except Interrupted as stop:  # recorded in the run directory, said in one line: no traceback
        raise SystemExit(stop.exit_code) from None
    except RunElsewhere as err:  # not a failure: the other process reports the run
        if hc.mode != RunMode.MULTIRUN:
            print(f"coevolve: {err}", file=sys.stderr)
            raise SystemExit(EXIT_ELSEWHERE) from None
        log.warning("%s", err)
        return {"status": "being run elsewhere", "error": str(err),
                "holder": str(err.holder or "another process")}
    except Exception as err:
        if hc.mode != RunMode.MULTIRUN:
            raise
        # one failed job must not stop the sweep: it is recorded as failed in its
        # provenance.json and reported by the sweep summary at the end
        log.error("run failed: %s: %s", type(err).__name__, err)
        return {"status": "failed", "error": f"{type(err).__name__}: {err}"}


def saved_config_args(argv: list[str]) -> list[str]:
    """argv with `--config-dir <a run's .hydra>` turned into `--config-path <its absolute path>`.

    Hydra searches the app's coevolve/conf/ before a --config-dir, so its config.yaml would shadow
    the run's saved config.yaml and the defaults would run instead of the saved experiment. As the
    primary config directory, the saved record is what composes (typed by the schema in `main`),
    with REPEAT_HYDRA.
    """
    if any(a in ("-cp", "--config-path") or a.startswith("--config-path=") for a in argv):
        return argv
    out = list(argv)
    for i, arg in enumerate(out):
        if arg in ("-cd", "--config-dir") and i + 1 < len(out):
            where, span = out[i + 1], slice(i, i + 2)
        elif arg.startswith("--config-dir="):
            where, span = arg.split("=", 1)[1], slice(i, i + 1)
        else:
            continue
        saved = Path(where).expanduser()
        if (saved / "config.yaml").is_file() and (saved / "hydra.yaml").is_file():
            out[span] = ["--config-path", str(saved.resolve())]
            out += REPEAT_HYDRA
        break
    return out


# The saved record is a task config: Hydra's own settings come from its defaults, which write
# .hydra/ and open the log file before the run layer can refuse a directory. Leave both to it,
# as coevolve/conf/config.yaml does.
REPEAT_HYDRA = ["hydra.output_subdir=null", "~hydra.job_logging.handlers.file",
                "hydra.job_logging.root.handlers=[console]"]


def cli() -> None:
    """The `coevolve` command, the same as `python -m coevolve`."""
    numerics.ensure_pinned()  # re-executes under CPU-independent numerics, before any result
    sys.argv = saved_config_args(sys.argv)
    try:
        with stop_signals():  # a basic launcher's sweep, and Hydra's own work around the run
            main()
    except Interrupted as stop:
        sys.exit(stop.exit_code)


if __name__ == "__main__":
    cli()
