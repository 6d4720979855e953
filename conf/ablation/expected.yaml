# @package _global_
# Payoffs over the whole belief instead of the most likely type.
agent:
  bayes_nash: {type_selection: expected}
