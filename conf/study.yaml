# bnash study run|tokens|export|analyze: one study of conf/study/, chosen with study=<name>, where
# its files go, and its server. `bnash study tokens study=example n=40` writes 40 participant links;
# `bnash study run study=example` serves them.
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
# bnash study run: the server
host: 127.0.0.1              # this machine only; any other address needs the tokens and the researcher's secret
port: 8766                   # base_url's port; 0: any free port
max_games: 8                 # concurrent games, one per participant's tab
agent_processes: 2           # worker processes the agents plan in
drop_after_s: 900            # a session without a tab or an event this long is marked dropped
secure_cookie: false         # true behind TLS (https): the session cookies are then sent over https only

hydra:
  output_subdir: null
  run:
    dir: .
