# PPO settings for PPO_BC: PPO with a frozen BC partner, started from PPO_SP's weights.
total_env_steps: 2000000
shaping_anneal_env_steps: 1000000
entropy_coeff_start: 0.03
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 1000000
runner: batched
num_env_runners: 0                # sample in the driver (see sp.yaml)
num_envs_per_env_runner: 30       # one whole episode per game per 12,000-step batch
