# PPO settings for each PPO_noop^p member. Members start from PPO_SP's weights, so they need
# fewer steps and less exploration than self-play from scratch.
total_env_steps: 1000000
shaping_anneal_env_steps: 500000
entropy_coeff_start: 0.03
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 500000
runner: batched
num_env_runners: 0                # each member samples inside its own Ray task
num_envs_per_env_runner: 30       # one whole episode per game per 12,000-step batch
