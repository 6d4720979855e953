# PPO settings for PPO_SP (self-play). Unlisted keys keep bnash.config.PPOSettings' defaults.
total_env_steps: 3000000          # about 5 minutes at ~10,000 env steps/s on 2 cores (benchmarks/train_speed.py)
shaping_anneal_env_steps: 1500000 # shaped reward factor 1 -> 0 over the first half
entropy_coeff_start: 0.1
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 1500000
num_epochs: 4                     # the learner's update is ~70% of an iteration; 4 epochs still reach 200 (README, Training speed)
runner: batched                   # all games of a runner in one numba call (bnash/train/batched_runner.py)
num_env_runners: 0                # sample in the driver: no transfer, and PPO samples and learns in turn anyway
num_envs_per_env_runner: 30       # games stepped together: 30 x 400 steps = one whole episode per game per 12,000-step batch
