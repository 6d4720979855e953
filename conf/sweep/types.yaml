# @package _global_
# Sweep the type set: the paper's pairs, and larger sets with more noop rates.
defaults:
  - override /hydra/launcher: bnash_ray

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent.types: "[ppo_sp,ppo_noop0.75],[ppo_sp,ppo_noop0.25,ppo_noop0.5,ppo_noop0.75],[ppo_bc,ppo_noop0.75],[ppo_bc,ppo_sp,ppo_noop0.5,ppo_noop0.75]"
      partner.policy: ppo_sp,h_proxy
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: types
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
