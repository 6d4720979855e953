# bnash play: a browser game of a person with an agent (Bayes-Nash by default), its belief live
# beside the game. Open the printed URL; arrow keys move, space interacts. Every game is recorded
# into the play split of the human-data cache under data_dir.
defaults:
  - play_schema
  - override hydra/job_logging: none    # bnash play logs its own lines (games, malformed messages)
  - override hydra/hydra_logging: none
  - _self_

layout: cramped_room
horizon_steps: 400          # steps per game, as in the 2019 study
tick_ms: 150                # the 2019 web game's rate; pressing nothing is STAY
human_seat: 0               # 0: you are blue (player 0); 1: green
agent:                      # any agent bnash knows: kind=policy policy=ppo_bc, or _target_=my_pkg.MyAgent
  kind: bayes_nash
  types: [ppo_sp, ppo_noop0.75]
  bayes_nash: {}            # batched planning (the default): a worker plans its waiting games in one call
host: 127.0.0.1             # this machine only
port: 8765                  # 0: any free port
data_dir: ${oc.env:BNASH_DATA_DIR,data}
max_games: 8                # concurrent games (one per browser tab)

hydra:
  output_subdir: null
  run:
    dir: .
