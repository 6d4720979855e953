# A partner that wants to be the one who serves (both seats of its self-play compete for it).
name: server
reward:
  serving: 10.0
pot: null
