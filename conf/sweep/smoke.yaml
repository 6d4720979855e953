# @package _global_
# A seconds-long sweep that needs no trained model: baseline agents with a baseline partner.
#   bnash evaluate +sweep=smoke
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent.policy: "random,stay,'noop(random,0.5)'"
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: smoke
      results_dir: null  # the results table and figure; null: <hydra.sweep.dir>/results
      overwrite: false  # true: replace the results results_dir already holds (else refused)
agent:
  kind: policy
partner:
  policy: random
seeds: [0, 1]
episodes_per_seed: 2
env:
  horizon_steps: 40
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
