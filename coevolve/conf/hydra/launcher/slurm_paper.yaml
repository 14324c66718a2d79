# The paper's campaign on Slurm (budget=paper, 1e8 steps per run, a few hours on 8 cores): 8 cores
# per run, a 12-hour limit per submission, requeued on time-out up to 10 times, resuming from the
# checkpoint.
#   make paper LAUNCHER=hydra/launcher=slurm_paper
defaults:
  - slurm

timeout_min: 720
cpus_per_task: 8
mem_gb: 4  # a worker takes about 100 MB
max_num_timeout: 10
