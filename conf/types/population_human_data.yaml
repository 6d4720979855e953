# @package agent
# The population types plus PPO_BC (robot PPO_BC, human model BC): with human data.
# Use: bnash evaluate +types=population_human_data
types:
  - ppo_bc
  - ppo_sp
  - ppo_noop0.75
  - {name: skill_start, robot: br_ppo_sp_at0, human: ppo_sp_at0}
  - {name: skill_middle, robot: br_ppo_sp_at600k, human: ppo_sp_at600k}
  - {name: onion_fetcher, robot: br_ppo_bias_onion_fetcher, human: ppo_bias_onion_fetcher}
  - {name: dish_fetcher, robot: br_ppo_bias_dish_fetcher, human: ppo_bias_dish_fetcher}
  - {name: server, robot: br_ppo_bias_server, human: ppo_bias_server}
  - {name: no_potting, robot: br_ppo_bias_no_potting, human: ppo_bias_no_potting}
