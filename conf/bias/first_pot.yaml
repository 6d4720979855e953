# A partner that cooks in the first pot only (Layout.pot_cells order); for layouts with two pots.
name: first_pot
reward:
  potting: 2.0
pot: 0
