# bnash train sp: PPO_SP, self-play with one shared module for both seats.
defaults:
  - train_ppo_schema
  - env: cramped_room
  - train: sp
  - bias: none                # bias=<name> of conf/bias/: a biased partner (hidden-utility self-play)
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

name: ppo_sp
kind: ppo_sp
seed: 0
run_dir: runs/ppo_sp/${env.layout}/seed${seed}
export_path: null            # e.g. bnash/models/cramped_room/ppo_sp_s0.pt
partner:
  kind: self_play

hydra:
  run:
    dir: outputs/train_sp/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train_sp/${now:%Y-%m-%d_%H-%M-%S}
