"""The single entry point: `python -m coevolve [overrides]` for one run, `-m` for a sweep."""

from __future__ import annotations

import logging

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from coevolve.config import register

log = logging.getLogger("coevolve")
register()


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> dict | None:
    from coevolve.runner import run  # after Hydra: `--help` and `--cfg` stay fast

    hc = HydraConfig.get()
    try:
        return run(cfg, hc.runtime.output_dir, list(hc.overrides.task))
    except Exception as err:
        if hc.mode != RunMode.MULTIRUN:
            raise
        # one failed job must not stop the sweep: it is recorded as failed in its
        # provenance.json and reported by the sweep summary at the end
        log.error("run failed: %s: %s", type(err).__name__, err)
        return {"status": "failed", "error": f"{type(err).__name__}: {err}"}


if __name__ == "__main__":
    main()
