# @package agent
# The paper's set without human data, with more noop rates. Use: bnash evaluate +types=paper_noop_rates
types: [ppo_sp, ppo_noop0.25, ppo_noop0.5, ppo_noop0.75]
