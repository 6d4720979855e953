"""Training with Ray RLlib and torch: PPO (:mod:`~bnash.train.ppo`), the PPO_noop^p population, and
behaviour cloning of the human trials (:mod:`~bnash.train.bc`, plain torch)."""
