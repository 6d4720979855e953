# @package agent
# population.yaml without the skill-level types (an ablation by family). Use: bnash evaluate +types=population_without_skills
types:
  - ppo_sp
  - ppo_noop0.75
  - {name: onion_fetcher, robot: br_ppo_bias_onion_fetcher, human: ppo_bias_onion_fetcher}
  - {name: dish_fetcher, robot: br_ppo_bias_dish_fetcher, human: ppo_bias_dish_fetcher}
  - {name: server, robot: br_ppo_bias_server, human: ppo_bias_server}
  - {name: no_potting, robot: br_ppo_bias_no_potting, human: ppo_bias_no_potting}
