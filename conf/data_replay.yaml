# bnash data replay: replay every logged human transition through the simulator, exactly.
defaults:
  - data_replay_schema
  - override hydra/job_logging: none    # bnash prints its own progress; Hydra leaves logging alone
  - override hydra/hydra_logging: none
  - _self_

data_dir: ${oc.env:BNASH_DATA_DIR,data}

hydra:
  output_subdir: null
  run:
    dir: .
