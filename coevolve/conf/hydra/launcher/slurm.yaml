# Slurm through submitit: one array task per run; evaluation.workers follows cpus_per_task (the
# job's SLURM_CPUS_PER_TASK). A job near its time limit gets USR2 signal_delay_s seconds before
# and is requeued (up to max_num_timeout times); so is a pre-empted one (--requeue). Either way it
# resumes from its last checkpoint (at most run.checkpoint_seconds old).
#   python -m coevolve -m hydra/launcher=slurm robot=walker condition=fixed,coevolving seed='range(20)' budget=demo
# Add hydra.launcher.partition=... (and account=..., qos=...) as your cluster wants.
defaults:
  - submitit_slurm

# hydra-submitit-launcher's, with a driver that asks squeue before it believes a requeued job
# FAILED (coevolve/slurm.py)
_target_: hydra_plugins.coevolve_slurm.RequeueAwareSlurmLauncher
name: coevolve
timeout_min: 60
cpus_per_task: 4
mem_gb: 4
signal_delay_s: 120
max_num_timeout: 3
additional_parameters:
  requeue: true
