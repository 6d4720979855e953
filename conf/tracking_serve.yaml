# bnash tracking serve: one MLflow server for every node of a cluster, on PostgreSQL, with MLflow's
# basic auth and artifacts proxied over HTTP (no shared filesystem). The admin account comes from
# MLFLOW_TRACKING_USERNAME / MLFLOW_TRACKING_PASSWORD in the environment, never from this file.
#   MLFLOW_TRACKING_USERNAME=alice MLFLOW_TRACKING_PASSWORD=... bnash tracking serve host=10.0.0.1
defaults:
  - tracking_serve_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

hydra:
  output_subdir: null
  run:
    dir: .
