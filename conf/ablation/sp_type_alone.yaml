# @package _global_
# The PPO_SP type alone through the planner.
agent:
  types: [ppo_sp]
