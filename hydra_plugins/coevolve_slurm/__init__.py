"""The launcher behind `hydra/launcher=slurm`: hydra-submitit-launcher's Slurm launcher, whose
driver does not give up on a job Slurm is requeueing (`coevolve.slurm`).

Hydra only instantiates launchers from the `hydra_plugins` namespace, hence this module; it
imports submitit only when a sweep launches, as hydra-submitit-launcher does, so that plugin
discovery stays fast for every other command.
"""

from __future__ import annotations

from collections.abc import Sequence

from hydra.core.utils import JobReturn
from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher


class RequeueAwareSlurmLauncher(SlurmLauncher):
    def launch(self, job_overrides: Sequence[Sequence[str]],
               initial_job_idx: int) -> Sequence[JobReturn]:
        from coevolve.slurm import requeue_aware

        with requeue_aware():
            return super().launch(job_overrides, initial_job_idx)
