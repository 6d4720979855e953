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
  # The partner-population stages' agents (cramped_room only: elsewhere their cells stay blank).
  - {name: FCP, policy: fcp}
  - name: Bayes-Nash_population  # conf/types/population.yaml's types: no human data
    kind: bayes_nash
    types:
      - ppo_sp
      - ppo_noop0.75
      - {name: skill_start, robot: br_ppo_sp_at0, human: ppo_sp_at0}
      - {name: skill_middle, robot: br_ppo_sp_at600k, human: ppo_sp_at600k}
      - {name: onion_fetcher, robot: br_ppo_bias_onion_fetcher, human: ppo_bias_onion_fetcher}
      - {name: dish_fetcher, robot: br_ppo_bias_dish_fetcher, human: ppo_bias_dish_fetcher}
      - {name: server, robot: br_ppo_bias_server, human: ppo_bias_server}
      - {name: no_potting, robot: br_ppo_bias_no_potting, human: ppo_bias_no_potting}
extra_partners:
  - {name: random, policy: random}
  - {name: stay, policy: stay}
seeds: [0, 1, 2, 3, 4]
# 20 episodes of 400 steps per cell, 10 in each seat, over 13 x 15 = 195 cells (the time of the
# last run is in benchmarks/results/crossplay_cramped_room.json).
episodes_per_seed: 4
# Episode seed s plays the models of training seed s; where those are not shipped, the cell is blank,
# naming the missing files. fallback_model_seed=0 plays seed 0's instead (and the table says so).
fallback_model_seed: null

hydra:
  run:
    dir: outputs/crossplay/hydra/${now:%Y-%m-%d_%H-%M-%S}
