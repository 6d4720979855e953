"""The tiny PPO budget the integration tests train with: one 400-step iteration, sampled in the
driver (no env runner), one SGD pass, two evaluation episodes."""

TINY_PPO = [
    "train.total_env_steps=400",
    "train.train_batch_size=400",
    "train.minibatch_size=200",
    "train.num_epochs=1",
    "train.num_env_runners=0",
    "train.num_envs_per_env_runner=1",
    "eval_episodes=2",
]
