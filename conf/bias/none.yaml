# No bias: the team's reward only.
name: none
reward: {}
pot: null
