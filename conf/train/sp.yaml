# PPO settings for PPO_SP (self-play). Unlisted keys keep bnash.config.PPOSettings' defaults.
total_env_steps: 3000000          # about 12 minutes at ~4,500 env steps/s on 2 cores
shaping_anneal_env_steps: 1500000 # shaped reward factor 1 -> 0 over the first half
entropy_coeff_start: 0.1
entropy_coeff_end: 0.01
entropy_anneal_env_steps: 1500000
num_env_runners: 2                # 2 sampling actors x 8 games each, learner in the driver
num_envs_per_env_runner: 8
