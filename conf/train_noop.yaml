# bnash train noop: the population PPO_noop^p, p in noop_probs, trained in parallel on Ray.
# Member p plays with PPO_SP that takes STAY with probability p; it starts from PPO_SP's weights.
defaults:
  - train_population_schema
  - env: cramped_room
  - train: noop
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

seed: 0
noop_probs: [0.0, 0.25, 0.5, 0.75, 1.0]
partner_policy: bnash/models/${env.layout}/ppo_sp_s${seed}.pt
init_from_partner: true
cpus_per_member: 0.4         # 5 members share 2 cores; on a cluster use 1 or more
run_dir: runs/ppo_noop/${env.layout}/seed${seed}
export_dir: null             # e.g. bnash/models/cramped_room

hydra:
  run:
    dir: outputs/train_noop/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train_noop/${now:%Y-%m-%d_%H-%M-%S}
