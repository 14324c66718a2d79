hydra:
  run:
    dir: outputs/${budget.name}/${robot.name}/${condition.name}/seed_${seed}
  sweep:
    dir: /work/main/results/study
    subdir: ${robot.name}/${condition.name}/seed_${seed}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: ${coevolve_jobs:}
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: coevolve
    header: 'coevolve: body and brain co-evolution with OpenAI-ES (or es=sep_cmaes)
      on PyBullet locomotors

      (Pagliuca & Nolfi, "The Dynamic of Body and Brain Co-Evolution").

      '
    footer: "Examples (`coevolve ...` is the same command as `python -m coevolve ...`):\n\
      \  python -m coevolve                                   # one smoke run: walker,\
      \ fixed, seed 0\n  python -m coevolve robot=cheetah condition=coevolving seed=3\
      \ budget=demo\n  python -m coevolve -m robot=walker,cheetah condition=fixed,coevolving\
      \ seed='range(20)' budget=paper\n  python -m coevolve condition=pre_evolved\
      \ condition.source=outputs/demo/walker/coevolving/seed_0\n  python -m coevolve\
      \ --cfg job                         # print the composed config\n  python -m\
      \ coevolve -m ... hydra/launcher=local       # parallel here (joblib, cores\
      \ split)\n  python -m coevolve -m ... hydra/launcher=slurm       # Slurm (also\
      \ slurm_paper, submitit_slurm, submitit_local, joblib)\n  python -m coevolve\
      \ --config-dir <run>/.hydra --config-name config hydra.run.dir=<new dir>   #\
      \ repeat a run\n  python -m coevolve.provenance <run or sweep dir>     # what\
      \ produced a run or sweep\n  python -m coevolve -m ... logger=mlflow       \
      \       # also log each run to MLflow (then: mlflow ui)\n  python -m coevolve.plan\
      \ <the sweep's overrides> --cores 128   # its cost, before launching\nRun directories:\
      \ <sweep dir>/<robot>/<condition>/seed_<seed> (docs/run-directory.md).\nPowered\
      \ by Hydra (https://hydra.cc); use --hydra-help for Hydra's own options.\n"
    template: '${hydra.help.header}

      == Config groups ==

      Choose one option per group (group=option):


      $APP_CONFIG_GROUPS

      == Config ==

      Override any key (key=value); the composed defaults:


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks:
    validate:
      _target_: coevolve.config.ValidateConfig
    sweep_summary:
      _target_: coevolve.sweep.SweepSummary
  output_subdir: null
  overrides:
    hydra:
    - hydra.sweep.dir=/work/main/results/study
    - hydra/launcher=local
    - hydra.mode=MULTIRUN
    task:
    - robot=chain7
    - condition=pre_evolved
    - condition.source_sweep=/work/main/results/study
    - seed=7
    - budget=study
    - budget.steps=5000000
  job:
    name: coevolve
    chdir: false
    override_dirname: budget.steps=5000000,budget=study,condition.source_sweep=/work/main/results/study,condition=pre_evolved,robot=chain7,seed=7
    id: coevolve_7
    num: 7
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/study2
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/study2/coevolve/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/main/results/study/chain7/pre_evolved/seed_7
    choices:
      logger: none
      es: openai_es
      budget: study
      condition: pre_evolved
      robot: chain7
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: coevolve
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: coevolve
      hydra/sweeper: basic
      hydra/launcher: local
      hydra/output: default
  verbose: false
