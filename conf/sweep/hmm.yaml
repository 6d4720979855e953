# @package _global_
# Sweep the HMM's stickiness ρ and emission floor ε, against both partners:
# 4 x 3 x 2 = 24 jobs of 5 seeds x 10 episodes (50 episodes a job). Size: 30.6 min on 2 cores,
# measured (benchmarks/results/sweeps/hmm/; the default agent, k = 4, H = 10 with leaf values: about
# 1.3 CPU seconds per 400-step episode alone, 2.9 with two jobs at once).
defaults:
  - override /hydra/launcher: bnash_ray
  - override /hydra/sweeper: bnash_basic  # composes once per choice of config groups, not per job, before the first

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
      # null: <hydra.sweep.dir>/results. The shipped results were written with
      # hydra.callbacks.mlflow_sweep.results_dir=benchmarks/results/sweeps/hmm (and overwrite=true to redo them).
      results_dir: null
      overwrite: false  # true: replace the results results_dir already holds (else refused)
seeds: [0, 1, 2, 3, 4]  # episode seeds (seed s plays training seed s's models; cramped_room ships seeds 0-4)
episodes_per_seed: 10  # per seed, half in each player position: sizes the sweep (see the top)
parallel: false
gif: false
tracking:
  experiment: bnash-sweeps
