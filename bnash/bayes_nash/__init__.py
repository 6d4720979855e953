"""The Bayes-Nash agent: HMM type inference and Nash play in k x k normal-form games.

Pure: imports neither Ray, MLflow nor Hydra.
"""
