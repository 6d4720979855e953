# @package _global_
# PPO training as a sweep: one parent MLflow run, one keyed child run a job, and a job whose worker
# or node dies run again elsewhere, resumed from its last checkpoint (shared, signed, through the
# tracking server; bnash/train/ppo/sweep_job.py). Five seeds of PPO_SP on a cluster, for example:
#   bnash train sp +sweep=train seed=0,1,2,3,4 hydra.launcher.address=HEAD_IP:6379 \
#       tracking.root=http://HEAD_IP:5000
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

hydra:
  mode: MULTIRUN
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: train
      results_dir: null  # the results table and figure; null: <hydra.sweep.dir>/results
      overwrite: false  # true: replace the results results_dir already holds (else refused)
