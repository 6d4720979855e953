# @package _global_
# Sweep the game size k and the planning horizon H of the Bayes-Nash agent, with and without leaf
# values, against both partners: 5 x 4 x 2 x 2 = 80 jobs.
#   bnash evaluate +sweep=k_horizon                       (local Ray, 2 CPUs)
#   bnash evaluate +sweep=k_horizon hydra.launcher.address=HEAD:6379   (a Ray cluster)
defaults:
  - override /hydra/launcher: bnash_ray

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent.bayes_nash.k: 1,2,4,8,16
      agent.bayes_nash.horizon: 5,10,20,40
      agent.bayes_nash.leaf_value: none,critic
      partner.policy: ppo_sp,h_proxy
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: k_horizon
parallel: false        # each job is one Ray task; its episodes run inside it
gif: false
tracking:
  experiment: bnash-sweeps
