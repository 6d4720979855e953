# bnash experiment: the paper's experiments 1 (partner PPO_SP) and 2 (partner H_proxy), both
# conditions (without / with human data), on the shipped models. `experiment=smoke` for a quick run.
defaults:
  - experiment_schema
  - _self_               # first, so that an experiment file (e.g. smoke) can change the budgets
  - env: cramped_room
  - experiment: paper
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

seeds: [0, 1, 2, 3, 4]
episodes_per_seed: 20   # 100 episodes of 400 steps per pairing, half in each position

hydra:
  run:
    dir: outputs/experiment/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/experiment/${now:%Y-%m-%d_%H-%M-%S}
