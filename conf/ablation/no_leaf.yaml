# @package _global_
# The paper's game: payoffs are the H-step reward sums, no leaf value.
agent:
  bayes_nash: {leaf_value: none}
