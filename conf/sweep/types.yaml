# @package _global_
# Sweep the type set (the configs of conf/types/) against both partners: the paper's pairs, larger
# sets with more noop rates, and the partner-population sets (one type per member, one mixture type
# per family, and the population plus PPO_BC): 7 x 2 = 14 jobs of 5 seeds x 20 episodes (100 episodes
# a job; with H_proxy the training seeds' spread, not the episodes, sets the errors). The population
# sets need cramped_room's population models (bnash pipeline population.enabled=true; shipped for
# seeds 0-4). Size: see benchmarks/results/sweeps/types/.
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +types: paper,paper_noop_rates,human_data,human_data_noop_rates,population,population_mixture,population_human_data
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
episodes_per_seed: 20  # per seed, half in each player position: sizes the sweep (see the top)
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
