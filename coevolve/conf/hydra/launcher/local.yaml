# Local parallel sweep (joblib): as many runs at once as this machine has cores, each with the
# cores left to it as evaluation.workers (cores // n_jobs), so the machine is not oversubscribed.
#   python -m coevolve -m hydra/launcher=local robot=walker condition=fixed,coevolving seed='range(4)'
# hydra.launcher.n_jobs=1: one run at a time, all cores as its workers.
defaults:
  - joblib

n_jobs: ${coevolve_jobs:}
