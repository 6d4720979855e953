"""The 2019 human-human trials: fetching, parsing into bnash states, the cache, and replay."""
