"""The Overcooked simulator: layouts, packed batched state, 2019 dynamics, observations, rendering.

Pure code: nothing here imports Ray, MLflow or Hydra.
"""
