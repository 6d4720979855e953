# @package _global_
# The PPO_noop^0.75 type alone through the planner.
agent:
  types: [ppo_noop0.75]
