# The forced_coordination kitchen of the 2019 study.
layout: forced_coordination
horizon_steps: 400
observation: features
shuffle_positions: true
