# bnash study tokens|export|analyze (and run): one study of conf/study/, chosen with study=<name>,
# and where its files go. `bnash study tokens study=example n=40` writes 40 participant links.
defaults:
  - study_command_schema
  - study: example
  - override hydra/job_logging: none    # the study commands print their own lines
  - override hydra/hydra_logging: none
  - _self_

study_dir: ${oc.env:BNASH_STUDY_DIR,studies}/${study.name}   # tokens, the session log, private/ (links, secret)
data_dir: ${oc.env:BNASH_DATA_DIR,data}   # the human-data cache: the study's games are in its play split
n: 40                        # tokens: links to write
append: false                # tokens: add n links to an existing list
overwrite: false             # replace an existing token list, export or analysis
base_url: http://127.0.0.1:8766   # tokens: the study server's address, as participants reach it
export_dir: export           # under study_dir: sessions.csv, games.csv, answers.csv, data_dictionary.md
analysis_dir: analysis       # under study_dir: analysis.json, analysis.md, the figures
tracking:
  experiment: bnash-study

hydra:
  output_subdir: null
  run:
    dir: .
