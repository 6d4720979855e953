# The cramped_room kitchen of the 2019 study.
layout: cramped_room
horizon_steps: 400
observation: features
shuffle_positions: true
