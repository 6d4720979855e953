# @package _global_
# What each part of the Bayes-Nash agent adds (the paper's type set without human data), against
# PPO_SP and H_proxy: the default agent, the paper's game without leaf values, k = 1 (type switching
# only), best response instead of equilibria, type selection over the whole belief, and each type
# alone through the planner. benchmarks/ablations.py runs the same rows with the single policies
# and the oracle beside them.
#   bnash evaluate +sweep=ablations
defaults:
  - override /hydra/launcher: bnash_ray

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +ablation: default,no_leaf,k1,best_response,expected,sp_type_alone,noop_type_alone
      partner.policy: ppo_sp,h_proxy
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: ablations
agent:
  kind: bayes_nash
  types: [ppo_sp, ppo_noop0.75]
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
