"""Training with Ray RLlib and torch: the only package besides tracking that imports Ray."""
