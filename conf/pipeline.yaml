# bnash pipeline: data, PPO_SP, the PPO_noop^p population, BC and H_proxy, PPO_BC, then both of the
# paper's experiments, for every seed in `seeds`. Stages whose models exist are skipped
# (overwrite=true retrains them). Example: bnash pipeline seeds=[0,10,20] models_root=runs/models
defaults:
  - pipeline_schema
  - _self_
  - /env@sp.env: cramped_room
  - /train@sp.train: sp
  - /env@noop.env: cramped_room
  - /train@noop.train: noop
  - /env@ppo_bc.env: cramped_room
  - /train@ppo_bc.train: ppo_bc
  - /env@experiment.env: cramped_room
  - /experiment@experiment: paper
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

layout: cramped_room
seeds: [0]
models_root: bnash/models
data:
  data_dir: ${oc.env:BNASH_DATA_DIR,data}
bc:
  data_dir: ${data.data_dir}
experiment:
  episodes_per_seed: 20

hydra:
  run:
    dir: outputs/pipeline/${now:%Y-%m-%d_%H-%M-%S}
