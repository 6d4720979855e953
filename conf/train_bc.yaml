# bnash train bc: behaviour cloning of the 2019 human trials. BC is fitted on the train split (a
# partner to train and play with), H_proxy on the test split (for evaluation only).
defaults:
  - train_bc_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

layout: cramped_room
data_dir: ${oc.env:BNASH_DATA_DIR,data}
seed: 0
max_epochs: 100              # early stopping on the validation loss usually ends sooner
patience: 10
batch_size: 64
lr: 0.001
hidden: [64, 64]
observation: featurize_2019  # the 2019 featurize_state; features = bnash's compact features
history: none                # prev_action adds the player's own previous action (beyond 2019)
val_fraction: 0.15           # of the games; at least one game is held out
unstuck: true                # the exported models play with the 2019 unstuck rule by default
which: [bc, h_proxy]
run_dir: runs/bc/${layout}/seed${seed}
export_dir: null             # e.g. bnash/models/cramped_room (writes bc_s0.pt and h_proxy_s0.pt)
overwrite: false             # replace models already in export_dir

hydra:
  run:
    dir: outputs/train_bc/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train_bc/${now:%Y-%m-%d_%H-%M-%S}
