"""How a Slurm sweep's driver tells a job that ended from one Slurm is requeueing.

submitit's driver reads job states from `sacct`, which slurmdbd fills a moment late: while Slurm
requeues a job (USR2 before its time limit, a pre-emption), `sacct` can still show the attempt that
just ended as FAILED. submitit then gives up on a job that goes on and finishes its run, and the
sweep stops with `UncompletedJobError` (docs/slurm.md). slurmctld knows at once, so before a job
counts as ended in any state but COMPLETED this asks `squeue`: a job it still holds, pending or
running, has not ended. If `squeue` cannot answer, `sacct` is believed, as submitit would: a
sweep must never wait forever on a job nobody can see.
"""

from __future__ import annotations

import contextlib
import logging
import subprocess
from collections.abc import Iterator

from submitit.slurm.slurm import SlurmInfoWatcher, SlurmJob

log = logging.getLogger(__name__)

# the states in which a job has left Slurm's queue for good (squeue's JOB STATE CODES)
ENDED = frozenset({"BOOT_FAIL", "CANCELLED", "COMPLETED", "DEADLINE", "FAILED", "NODE_FAIL",
                   "OUT_OF_MEMORY", "PREEMPTED", "REVOKED", "TIMEOUT"})


def queued_state(job_id: str) -> str | None:
    """The state slurmctld holds job `job_id` in ("PENDING", "RUNNING", ...), or None when it
    holds none (the job is gone from the queue) or `squeue` cannot answer."""
    try:
        out = subprocess.run(["squeue", "--noheader", "--jobs", job_id, "--format", "%T"],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    states = out.stdout.split() if out.returncode == 0 else []
    return states[0].upper() if states else None


class RequeueAwareWatcher(SlurmInfoWatcher):
    """submitit's `sacct` watcher, asking `squeue` before it believes a job ended unfinished."""

    def __init__(self, delay_s: int = 60) -> None:
        super().__init__(delay_s=delay_s)
        self._held: set[str] = set()  # the jobs it waits for against sacct's word, said once

    def is_done(self, job_id: str, mode: str = "standard") -> bool:
        if not super().is_done(job_id, mode=mode):
            self._held.discard(job_id)
            return False
        said = self.get_state(job_id, mode="cache")
        if said.upper().startswith("COMPLETED"):
            return True
        queued = queued_state(job_id)
        if queued is None or queued in ENDED:
            return True
        if job_id not in self._held:
            self._held.add(job_id)
            log.info(f"job {job_id}: sacct says {said}, but Slurm holds it {queued} (requeued): "
                     "waiting for it")
        self._finished.discard(job_id)  # sacct will be asked again, as for any job not done
        return False


@contextlib.contextmanager
def requeue_aware() -> Iterator[None]:
    """submitit's Slurm jobs watched by a `RequeueAwareWatcher` while the block runs (every
    `SlurmJob` shares its class's watcher; the one it had is put back after)."""
    previous = SlurmJob.watcher
    SlurmJob.watcher = RequeueAwareWatcher(delay_s=previous._delay_s)
    try:
        yield
    finally:
        SlurmJob.watcher = previous
