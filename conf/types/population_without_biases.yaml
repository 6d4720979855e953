# @package agent
# population.yaml without the biased types (an ablation by family). Use: bnash evaluate +types=population_without_biases
types:
  - ppo_sp
  - ppo_noop0.75
  - {name: skill_start, robot: br_ppo_sp_at0, human: ppo_sp_at0}
  - {name: skill_middle, robot: br_ppo_sp_at600k, human: ppo_sp_at600k}
