# @package _global_
# The robot row with the best mean payoff; no equilibria.
agent:
  bayes_nash: {ablation: best_response}
