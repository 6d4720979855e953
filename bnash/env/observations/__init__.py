"""Observations: the encodings of a state that policies read, one module each, and their kinds by name.

- ``lossless_grid``: the reference's lossless planes without tomatoes, ``(22, h, w)`` uint8, for CNNs;
- ``compact_features``: bnash's ego-centric vector, ``(F,)`` float32 in [-1, 1], for MLPs;
- ``featurize_2019``: the 2019 ``featurize_state`` vector, ``(96,)`` float32, that the 2019 human
  models were cloned on;
- ``kinds``: the observation kinds by name (``grid``, ``features``, ``featurize_2019``,
  ``featurize_2019_counters``) and the :class:`Observer` that encodes one kind; what callers use.
"""

from bnash.env.observations.kinds import (
    OBSERVATION_KINDS,
    Observation,
    Observer,
    check_kind,
    check_observation,
    observation_shape,
)

__all__ = ["OBSERVATION_KINDS", "Observation", "Observer", "check_kind", "check_observation", "observation_shape"]
