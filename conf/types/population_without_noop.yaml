# @package agent
# population.yaml without the noop type PPO_noop^0.75 (an ablation by family). Use: bnash evaluate +types=population_without_noop
types:
  - ppo_sp
  - {name: skill_start, robot: br_ppo_sp_at0, human: ppo_sp_at0}
  - {name: skill_middle, robot: br_ppo_sp_at600k, human: ppo_sp_at600k}
  - {name: onion_fetcher, robot: br_ppo_bias_onion_fetcher, human: ppo_bias_onion_fetcher}
  - {name: dish_fetcher, robot: br_ppo_bias_dish_fetcher, human: ppo_bias_dish_fetcher}
  - {name: server, robot: br_ppo_bias_server, human: ppo_bias_server}
  - {name: no_potting, robot: br_ppo_bias_no_potting, human: ppo_bias_no_potting}
