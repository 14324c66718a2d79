"""The local Slurm cluster fixture, proven with a tiny throw-away Hydra app.

(a) a 3-job multirun through hydra/launcher=submitit_slurm finishes, one job per
    Slurm array task; (b) a job cancelled with scancel while it runs makes the
    multirun fail promptly (thanks to accounting) instead of hanging.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slurm
# The fixtures normally come from tests/conftest.py; requiring the plugin here as
# well keeps this file runnable on its own (pytest registers a plugin only once).
pytest_plugins = ["tests.slurm_cluster" if __package__ else "slurm_cluster"]

OUTER_TIMEOUT = 120  # a hang must fail the test, not CI

APP = textwrap.dedent(
    """
    import os
    import time
    from dataclasses import dataclass

    import hydra
    from hydra.core.config_store import ConfigStore
    from hydra.core.hydra_config import HydraConfig


    @dataclass
    class Config:
        x: int = 0
        sleep: float = 0.0


    ConfigStore.instance().store(name="config", node=Config)


    @hydra.main(version_base="1.3", config_path=None, config_name="config")
    def main(cfg: Config) -> None:
        time.sleep(cfg.sleep)
        out = os.path.join(HydraConfig.get().runtime.output_dir, "result.txt")
        with open(out, "w") as f:
            f.write(
                f"x={cfg.x} job={os.environ.get('SLURM_JOB_ID', '')} "
                f"array={os.environ.get('SLURM_ARRAY_JOB_ID', '')}\\n"
            )


    if __name__ == "__main__":
        main()
    """
)


def _multirun_cmd(app: Path, sweep_dir: Path, *overrides: str) -> list[str]:
    return [
        sys.executable, str(app), "--multirun",
        "hydra/launcher=submitit_slurm",
        "hydra.launcher.timeout_min=5",
        "hydra.launcher.cpus_per_task=1",
        "hydra.launcher.mem_gb=1",
        f"hydra.sweep.dir={sweep_dir}",
        *overrides,
    ]


@pytest.fixture
def app(tmp_path: Path) -> Path:
    path = tmp_path / "app.py"
    path.write_text(APP)
    return path


def test_multirun_three_jobs(slurm, app, tmp_path):
    sweep = tmp_path / "multirun"
    proc = subprocess.run(
        _multirun_cmd(app, sweep, "x=1,2,3"),
        cwd=tmp_path, env=slurm.env(), capture_output=True, text=True, timeout=OUTER_TIMEOUT,
    )
    assert proc.returncode == 0, f"multirun failed:\n{proc.stdout}\n{proc.stderr}"

    results = {}
    for i in range(3):
        text = (sweep / str(i) / "result.txt").read_text()
        fields = dict(kv.split("=", 1) for kv in text.split())
        results[fields["x"]] = fields
    assert sorted(results) == ["1", "2", "3"]
    job_ids = {r["job"] for r in results.values()}
    assert len(job_ids) == 3 and all(job_ids), results
    arrays = {r["array"] for r in results.values()}
    assert len(arrays) == 1, f"expected one sbatch array, got {results}"

    # Accounting saw them (this is what lets submitit notice killed jobs).
    (array,) = arrays
    deadline = time.monotonic() + 20
    while True:
        states = slurm.sacct_states(array)
        if len(states) == 3 and set(states.values()) == {"COMPLETED"}:
            break
        assert time.monotonic() < deadline, f"sacct -j {array}: {states}"
        time.sleep(0.5)


def test_cancelled_job_fails_the_multirun(slurm, app, tmp_path):
    sweep = tmp_path / "multirun"
    log = tmp_path / "hydra.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            _multirun_cmd(app, sweep, "x=7", "sleep=600"),
            cwd=tmp_path, env=slurm.env(), stdout=out, stderr=subprocess.STDOUT,
        )
        try:
            (job_id,) = slurm.wait_for_running(1, timeout=60)
            slurm.scancel(job_id)
            try:
                rc = proc.wait(timeout=OUTER_TIMEOUT)
            except subprocess.TimeoutExpired:
                pytest.fail(
                    f"multirun still running {OUTER_TIMEOUT}s after scancel {job_id} "
                    f"(hang: is accounting working?)\n{log.read_text()}"
                )
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    output = log.read_text()
    assert rc != 0, f"cancelled multirun exited 0:\n{output}"
    assert "UncompletedJobError" in output or "CANCELLED" in output, output
    assert not (sweep / "0" / "result.txt").exists()
