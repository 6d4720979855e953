# The counter_circuit kitchen of the 2019 study.
layout: counter_circuit
horizon_steps: 400
observation: features
shuffle_positions: true
