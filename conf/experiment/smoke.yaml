# @package _global_
defaults:
  - paper
  - _self_

# A smoke version of the paper's experiments: short episodes, one seed, small games.
name: smoke
seeds: [0]
episodes_per_seed: 2
gif: false
bayes_nash: {k: 2, plan_steps: 4}
env:
  horizon_steps: 40
