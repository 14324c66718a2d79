# each run also logged to MLflow as it goes (pip install -e '.[mlflow]'; docs/running.md):
# the resolved config as parameters, per-generation metrics, the final re-test, the best body
name: mlflow
tracking_uri: null  # MLflow's own default: $MLFLOW_TRACKING_URI, else sqlite ./mlflow.db here
experiment: coevolve-${budget.name}
