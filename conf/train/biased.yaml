# PPO settings for a biased partner: self-play started from PPO_SP with a bias reward that stays
# (it is the partner's habit), while the shaped reward anneals as in PPO_noop^p.
total_env_steps: 1000000
shaping_anneal_env_steps: 500000
entropy_coeff_start: 0.03
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 500000
num_epochs: 4
runner: batched                   # the bias reward is added in the batched runner's GameBatch
num_env_runners: 0                # each learner samples inside its own Ray task
num_envs_per_env_runner: 30       # one whole episode per game per 12,000-step batch
