# @package _global_
# What each part of the Bayes-Nash agent adds (the paper's type set without human data), against
# PPO_SP and H_proxy: the default agent, the paper's game without leaf values, k = 1 (type switching
# only), best response instead of equilibria, type selection over the whole belief, and each type
# alone through the planner. benchmarks/ablations.py runs the same rows with the single policies
# and the oracle beside them.
# 7 x 2 = 14 jobs of 5 seeds x 10 episodes (50 episodes a job). Size: about 12 min on 2 free
# cores (0.8 to 2.1 CPU seconds per 400-step episode: no_leaf the cheapest, expected, which plans
# with every type, the dearest; measured on the shipped cramped_room models). The larger-sample
# table, with a third partner and the oracle, is benchmarks/ablations.py's.
#   bnash evaluate +sweep=ablations
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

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
      # null: <hydra.sweep.dir>/results. The shipped results were written with
      # hydra.callbacks.mlflow_sweep.results_dir=benchmarks/results/sweeps/ablations (and overwrite=true to redo them).
      results_dir: null
      overwrite: false  # true: replace the results results_dir already holds (else refused)
agent:
  kind: bayes_nash
  types: [ppo_sp, ppo_noop0.75]
seeds: [0, 1, 2, 3, 4]  # episode seeds (seed s plays training seed s's models; cramped_room ships seeds 0-4)
episodes_per_seed: 10  # per seed, half in each player position: sizes the sweep (see the top)
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
