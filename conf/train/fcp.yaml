# PPO settings for FCP: PPO with a frozen population of PPO_SP seeds at their skill levels, started
# from PPO_SP's weights (Strouse et al. train from scratch; starting from PPO_SP halves the budget).
total_env_steps: 1500000
shaping_anneal_env_steps: 500000
entropy_coeff_start: 0.03
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 750000
num_epochs: 4
runner: batched                   # the population plays inside the batched runner's GameBatch
num_env_runners: 0                # sample in the driver (see sp.yaml)
num_envs_per_env_runner: 30       # one whole episode per game per 12,000-step batch
