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
  - /env@population.snapshots.env: cramped_room
  - /train@population.snapshots.train: sp
  - /env@population.fcp.env: cramped_room
  - /train@population.fcp.train: fcp
  - /env@population.biased.env: cramped_room
  - /train@population.biased.train: biased
  - /env@population.br.env: cramped_room
  - /train@population.br.train: br
  # Every bias the pipeline can train; population.biases picks some by name.
  - /bias@population.bias_defs.onion_fetcher: onion_fetcher
  - /bias@population.bias_defs.dish_fetcher: dish_fetcher
  - /bias@population.bias_defs.server: server
  - /bias@population.bias_defs.no_potting: no_potting
  - /bias@population.bias_defs.first_pot: first_pot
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
# Issue 22's human-data-free partners and their robots (bnash/population_stages.py); enabled=true
# runs them after PPO_BC, e.g. bnash pipeline seeds=[0,1,2,3,4] population.enabled=true run_experiments=false
population:
  enabled: false
  snapshot_at: [0, 600000]        # PPO_SP's skill levels besides the final one: its start and a middle (~half its return)
  fcp_seeds: [0, 1, 2, 3, 4]      # FCP plays with these seeds' PPO_SP at every level (3 x 5 = 15 members)
  fcp_with_biased: false
  biases: [onion_fetcher, dish_fetcher, server, no_potting]
  br_clusters:                    # one best response per cluster of seed s's models -> br_<name>_s<s>.pt
    - {name: ppo_sp_at0, members: [ppo_sp_at0]}
    - {name: ppo_sp_at600k, members: [ppo_sp_at600k]}
    - {name: ppo_bias_onion_fetcher, members: [ppo_bias_onion_fetcher]}
    - {name: ppo_bias_dish_fetcher, members: [ppo_bias_dish_fetcher]}
    - {name: ppo_bias_server, members: [ppo_bias_server]}
    - {name: ppo_bias_no_potting, members: [ppo_bias_no_potting]}
    # Clusters: one robot for a family, the types of conf/types/population_mixture.yaml
    - {name: skills, members: [ppo_sp_at0, ppo_sp_at600k, ppo_sp]}
    - {name: biased, members: [ppo_bias_onion_fetcher, ppo_bias_dish_fetcher, ppo_bias_server, ppo_bias_no_potting]}
  cpus_per_member: 1.0            # biased and best-response learners two at a time on 2 cores

hydra:
  run:
    dir: outputs/pipeline/${now:%Y-%m-%d_%H-%M-%S}
