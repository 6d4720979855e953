# PPO settings for a best response to a population member or cluster: PPO with it as a frozen
# partner, started from PPO_SP's weights (as PPO_noop^p and PPO_BC are).
total_env_steps: 1000000
shaping_anneal_env_steps: 500000
entropy_coeff_start: 0.03
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 500000
num_epochs: 4
runner: batched
num_env_runners: 0                # each learner samples inside its own Ray task
num_envs_per_env_runner: 30       # one whole episode per game per 12,000-step batch
