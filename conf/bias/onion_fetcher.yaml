# A partner that prefers the onion work: taking onions from the dispenser and putting them in a pot.
name: onion_fetcher
reward:
  onion_pickup: 2.0
  potting: 2.0
pot: null
