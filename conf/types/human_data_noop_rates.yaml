# @package agent
# Human data and the self-play types together. Use: bnash evaluate +types=human_data_noop_rates
types: [ppo_bc, ppo_sp, ppo_noop0.5, ppo_noop0.75]
