# Hydra's default job logging, without its file handler: the run layer opens the run's
# coevolve.log itself (coevolve.rundir.job_log), once it knows the directory is this run's, so a
# refused, finished or unwritable directory is never touched and a job that cannot write its
# directory fails alone instead of stopping the sweep.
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
  handlers: [console]

disable_existing_loggers: false
