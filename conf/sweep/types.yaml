# @package _global_
# Sweep the type set: the paper's pairs, and larger sets with more noop rates, against both
# partners: 4 x 2 = 8 jobs of 5 seeds x 40 episodes (200 episodes a job). Size: 36.6 min on 2 free
# cores, measured (benchmarks/results/sweeps/types/; about 2.7 CPU seconds per 400-step episode
# with two jobs at once, 2 or 4 types alike).
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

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
      # null: <hydra.sweep.dir>/results. The shipped results were written with
      # hydra.callbacks.mlflow_sweep.results_dir=benchmarks/results/sweeps/types (and overwrite=true to redo them).
      results_dir: null
      overwrite: false  # true: replace the results results_dir already holds (else refused)
seeds: [0, 1, 2, 3, 4]  # episode seeds (seed s plays training seed s's models; cramped_room ships seeds 0-4)
episodes_per_seed: 40  # per seed, half in each player position: sizes the sweep (see the top)
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
