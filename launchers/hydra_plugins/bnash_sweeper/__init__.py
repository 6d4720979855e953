"""bnash's Hydra sweeper plugin: Hydra's basic sweeper with a batch check that scales
(``hydra/sweeper=bnash_basic``, see :mod:`.sweeper`)."""
