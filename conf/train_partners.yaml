# bnash train partners: PPO_SP, then the PPO_noop^p population with that PPO_SP as partner.
defaults:
  - train_partners_schema
  - /env@sp.env: cramped_room
  - /train@sp.train: sp
  - /env@noop.env: cramped_room
  - /train@noop.train: noop
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

seed: 0
models_dir: bnash/models/${sp.env.layout}
overwrite: false             # true: replace the policies in models_dir and the checkpoints of both stages
sp:
  overwrite: ${overwrite}
  name: ppo_sp
  kind: ppo_sp
  seed: ${seed}
  run_dir: runs/ppo_sp/${sp.env.layout}/seed${seed}
  export_path: ${models_dir}/ppo_sp_s${seed}.pt
noop:
  seed: ${seed}
  overwrite: ${overwrite}
  partner_policy: ${sp.export_path}
  run_dir: runs/ppo_noop/${noop.env.layout}/seed${seed}
  export_dir: ${models_dir}

hydra:
  run:
    dir: outputs/train_partners/${now:%Y-%m-%d_%H-%M-%S}
