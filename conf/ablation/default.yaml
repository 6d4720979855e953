# @package _global_
# The default Bayes-Nash agent (leaf values from the type's critic).
agent:
  bayes_nash: {}
