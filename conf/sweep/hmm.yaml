# @package _global_
# Sweep the HMM's stickiness ρ and emission floor ε, against both partners.
defaults:
  - override /hydra/launcher: bnash_ray

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent.bayes_nash.stay_prob: 0.8,0.9,0.95,0.99
      agent.bayes_nash.floor: 0.01,0.1,0.3
      partner.policy: ppo_sp,h_proxy
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: hmm
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
