# A partner that prefers the dish work: taking dishes from the dispenser and soups from the pot.
name: dish_fetcher
reward:
  dish_pickup: 2.0
  soup_pickup: 3.0
pot: null
