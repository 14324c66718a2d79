# coevolve: one run (or, with -m, a sweep) composed from the groups below.
#   python -m coevolve robot=cheetah condition=coevolving seed=3 budget=demo
defaults:
  - schema
  - robot: walker
  - condition: fixed
  - budget: smoke
  - es: openai_es
  - logger: none
  - _self_
  - override hydra/help: coevolve
  - override hydra/job_logging: coevolve

seed: 0

hydra:
  output_subdir: null  # .hydra/ is written by the run layer once the directory is known to be the run's
  run:
    dir: outputs/${budget.name}/${robot.name}/${condition.name}/seed_${seed}
  sweep:
    dir: multirun/${budget.name}
    subdir: ${robot.name}/${condition.name}/seed_${seed}
  job:
    name: coevolve  # the log file (coevolve.log in each run dir) and the Slurm job name
    chdir: false
  callbacks:
    validate:  # bad values are refused before a run or sweep directory is made
      _target_: coevolve.config.ValidateConfig
    sweep_summary:
      _target_: coevolve.sweep.SweepSummary
