# bnash data fetch: download the 2019 human-human trials and convert them to the bnash cache.
defaults:
  - data_fetch_schema
  - override hydra/job_logging: none    # bnash prints its own progress; Hydra leaves logging alone
  - override hydra/hydra_logging: none
  - _self_

data_dir: ${oc.env:BNASH_DATA_DIR,data}  # where the cache goes
source_path: null                        # or a local overcooked_ai-1.1.0.tar.gz / folder of pickles

hydra:
  output_subdir: null  # a data job keeps no per-run folder
  run:
    dir: .
