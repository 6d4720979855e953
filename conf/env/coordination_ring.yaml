# The coordination_ring kitchen of the 2019 study.
layout: coordination_ring
horizon_steps: 400
observation: features
shuffle_positions: true
