# bnash train ppo_bc: PPO_BC, a PPO learner trained with a frozen BC partner (an inference-only
# module). Seats are shuffled per episode; the learner starts from PPO_SP's weights.
defaults:
  - train_ppo_schema
  - env: cramped_room
  - train: ppo_bc
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

name: ppo_bc
kind: ppo_bc
seed: 0
run_dir: runs/ppo_bc/${env.layout}/seed${seed}
export_path: null            # e.g. bnash/models/cramped_room/ppo_bc_s0.pt
init_from: bnash/models/${env.layout}/ppo_sp_s${seed}.pt
partner:
  kind: fixed
  policy: bnash/models/${env.layout}/bc_s${seed}.pt
  noop_prob: 0.0
  # Carroll et al.'s schedule scaled to the 2M-step budget: self-play only for the first 133k steps,
  # then the share of episodes with BC rises linearly to 1 at the end (their 2e5 and 6e6 of 6e6).
  # The shipped PPO_BC was trained with it (benchmarks/ppo_bc_schedules.py: 168.7 ± 2.2 with BC,
  # against 165.0 ± 3.4 with BC in every episode, within noise). [] puts BC in every episode.
  share_schedule: [[0, 0], [133000, 0], [2000000, 1]]

hydra:
  run:
    dir: outputs/train_ppo_bc/${now:%Y-%m-%d_%H-%M-%S}
