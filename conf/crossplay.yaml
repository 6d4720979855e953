# bnash crossplay: every agent (the rows) with every partner (the columns: the same agents, then
# random and stay), in both seats over seeds; one Ray task per cell with parallel=true (a cluster by
# ray.address). Writes a heatmap and tables (md, csv, json) to output_dir and logs them to MLflow.
# Another layout: `bnash crossplay env=asymmetric_advantages` (cells of missing models stay blank).
defaults:
  - crossplay_schema
  - env: cramped_room
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

agents:
  - {name: PPO_SP, policy: ppo_sp}
  - {name: PPO_noop0, policy: ppo_noop0}
  - {name: PPO_noop0.25, policy: ppo_noop0.25}
  - {name: PPO_noop0.5, policy: ppo_noop0.5}
  - {name: PPO_noop0.75, policy: ppo_noop0.75}
  - {name: PPO_noop1, policy: ppo_noop1}
  - {name: BC, policy: bc}
  - {name: H_proxy, policy: h_proxy}
  - {name: PPO_BC, policy: ppo_bc}
  - {name: Bayes-Nash, kind: bayes_nash, types: [ppo_sp, ppo_noop0.75]}         # without human data
  - {name: Bayes-Nash_human, kind: bayes_nash, types: [ppo_bc, ppo_noop0.75]}   # with human data
extra_partners:
  - {name: random, policy: random}
  - {name: stay, policy: stay}
seeds: [0, 1, 2, 3, 4]
# 20 episodes of 400 steps per cell, 10 in each seat, over 11 x 13 = 143 cells. Measured per cell:
# about 21 CPU s with one Bayes-Nash player (40 cells), 46 with two (4), 1 without (99): about
# 1,100 CPU s in all, some 10 minutes on 2 free cores.
episodes_per_seed: 4
# Episode seed s plays the models of training seed s; where those are not shipped, the cell is blank,
# naming the missing files. fallback_model_seed=0 plays seed 0's instead (and the table says so).
fallback_model_seed: null

hydra:
  run:
    dir: outputs/crossplay/hydra/${now:%Y-%m-%d_%H-%M-%S}
