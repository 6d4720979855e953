# @package agent
# The population as two family types, each a mixture over its members (bnash.policies.base.MixturePolicy:
# the HMM scores the partner by the mean of the members' distributions), its robot the best response to
# the whole family (population.br_clusters skills and biased), with PPO_SP and PPO_noop^0.75 as in the
# paper. Against population.yaml's one type per member. Use: bnash evaluate +types=population_mixture
types:
  - ppo_sp
  - ppo_noop0.75
  - {name: skills, robot: br_skills, human: "mixture(ppo_sp_at0,ppo_sp_at600k,ppo_sp)"}
  - {name: biased, robot: br_biased, human: "mixture(ppo_bias_onion_fetcher,ppo_bias_dish_fetcher,ppo_bias_server,ppo_bias_no_potting)"}
