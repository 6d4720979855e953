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

hydra:
  run:
    dir: outputs/train_ppo_bc/${now:%Y-%m-%d_%H-%M-%S}
