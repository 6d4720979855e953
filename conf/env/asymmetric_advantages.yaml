# The asymmetric_advantages kitchen of the 2019 study.
layout: asymmetric_advantages
horizon_steps: 400
observation: features
shuffle_positions: true
