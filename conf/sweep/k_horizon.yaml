# @package _global_
# Sweep the game size k and the planning horizon H of the Bayes-Nash agent, with and without leaf
# values, against both partners: 5 x 4 x 2 x 2 = 80 jobs of 5 seeds x 10 episodes (50 episodes a
# job, 5 in each player position per seed, played as one batch of 5 games). Size: see
# benchmarks/results/sweeps/k_horizon/ (its wall clock, on 2 cores, nothing else running).
#   bnash evaluate +sweep=k_horizon                       (local Ray, 2 CPUs)
#   bnash evaluate +sweep=k_horizon hydra.launcher.address=HEAD:6379   (a Ray cluster)
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent.bayes_nash.k: 1,2,4,8,16
      agent.bayes_nash.plan_steps: 5,10,20,40
      agent.bayes_nash.leaf_value: none,critic
      partner.policy: ppo_sp,h_proxy
  callbacks:
    mlflow_sweep:
      _target_: bnash.sweeps.MlflowSweepCallback
      experiment: ${tracking.experiment}
      root: ${tracking.root}
      name: k_horizon
      # null: <hydra.sweep.dir>/results. The shipped results were written with
      # hydra.callbacks.mlflow_sweep.results_dir=benchmarks/results/sweeps/k_horizon (and overwrite=true to redo them).
      results_dir: null
      overwrite: false  # true: replace the results results_dir already holds (else refused)
seeds: [0, 1, 2, 3, 4]  # episode seeds (seed s plays training seed s's models; cramped_room ships seeds 0-4)
episodes_per_seed: 10  # per seed, half in each player position: sizes the sweep (see the top)
parallel: false        # each job is one Ray task; its episodes run inside it
gif: false
tracking:
  experiment: bnash-sweeps
