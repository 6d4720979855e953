# @package agent
# Human-data-free types from the partner-population stages (bnash pipeline population.enabled=true):
# each is (robot best response, human model), one per population member of the seed, with PPO_SP
# and PPO_noop^0.75 as in the paper. Use: bnash evaluate +types=population
types:
  - ppo_sp
  - ppo_noop0.75
  - {name: skill_start, robot: br_ppo_sp_at0, human: ppo_sp_at0}
  - {name: skill_middle, robot: br_ppo_sp_at600k, human: ppo_sp_at600k}
  - {name: onion_fetcher, robot: br_ppo_bias_onion_fetcher, human: ppo_bias_onion_fetcher}
  - {name: dish_fetcher, robot: br_ppo_bias_dish_fetcher, human: ppo_bias_dish_fetcher}
  - {name: server, robot: br_ppo_bias_server, human: ppo_bias_server}
  - {name: no_potting, robot: br_ppo_bias_no_potting, human: ppo_bias_no_potting}
