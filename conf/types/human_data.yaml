# @package agent
# The paper's type set with human data: PPO_BC (human model BC) and PPO_noop^0.75. Use: bnash evaluate +types=human_data
types: [ppo_bc, ppo_noop0.75]
