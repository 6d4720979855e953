# @package _global_
# k = 1: one sequence per player, no game; type switching only.
agent:
  bayes_nash: {ablation: k1}
