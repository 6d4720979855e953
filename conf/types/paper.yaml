# @package agent
# The paper's type set without human data: PPO_SP and PPO_noop^0.75. Use: bnash evaluate +types=paper
types: [ppo_sp, ppo_noop0.75]
