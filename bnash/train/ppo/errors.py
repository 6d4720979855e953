"""The one error of the PPO trainer."""


class TrainingError(RuntimeError):
    """A training run cannot start or resume."""
