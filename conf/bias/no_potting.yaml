# A partner that avoids putting onions in the pot, leaving that to the other player.
name: no_potting
reward:
  potting: -3.0
pot: null
