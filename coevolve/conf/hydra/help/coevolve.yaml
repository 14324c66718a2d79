app_name: coevolve
header: |
  coevolve: body and brain co-evolution with OpenAI-ES (or es=sep_cmaes) on PyBullet locomotors
  (Pagliuca & Nolfi, "The Dynamic of Body and Brain Co-Evolution").
footer: |
  Examples (`coevolve ...` is the same command as `python -m coevolve ...`):
    python -m coevolve                                   # one smoke run: walker, fixed, seed 0
    python -m coevolve robot=cheetah condition=coevolving seed=3 budget=demo
    python -m coevolve -m robot=walker,cheetah condition=fixed,coevolving seed='range(20)' budget=paper
    python -m coevolve condition=pre_evolved condition.source=outputs/demo/walker/coevolving/seed_0
    python -m coevolve --cfg job                         # print the composed config
    python -m coevolve -m ... hydra/launcher=local       # parallel here (joblib, cores split)
    python -m coevolve -m ... hydra/launcher=slurm       # Slurm (also slurm_paper, submitit_slurm, submitit_local, joblib)
    python -m coevolve --config-dir <run>/.hydra --config-name config hydra.run.dir=<new dir>   # repeat a run
    python -m coevolve.provenance <run or sweep dir>     # what produced a run or sweep
    python -m coevolve -m ... logger=mlflow              # also log each run to MLflow (then: mlflow ui)
    python -m coevolve.plan <the sweep's overrides> --cores 128   # its cost, before launching
  Run directories: <sweep dir>/<robot>/<condition>/seed_<seed> (docs/run-directory.md).
  Powered by Hydra (https://hydra.cc); use --hydra-help for Hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups ==
  Choose one option per group (group=option):

  $APP_CONFIG_GROUPS
  == Config ==
  Override any key (key=value); the composed defaults:

  $CONFIG

  ${hydra.help.footer}
