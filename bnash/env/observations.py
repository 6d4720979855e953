"""Observation kinds: one name per encoding of a state, and the one place that maps names to encoders.

=========================== ==================== ==============================================
kind                        shape (one player)   encoding
=========================== ==================== ==============================================
``features``                ``(F,)`` float32     bnash's compact features (``encoding.py``)
``grid``                    ``(22, h, w)`` uint8 the lossless grid (``encoding.py``)
``featurize_2019``          ``(96,)`` float32    the 2019 ``featurize_state`` (``featurize.py``),
                                                 no counter goals, as the 2019 human models
``featurize_2019_counters`` ``(96,)`` float32    the same with every counter a motion goal
=========================== ==================== ==============================================

A policy file names its kind (``EncodingSpec.observation``), so a policy always encodes what it
was trained on; :func:`check_observation` turns a mismatch into an error naming both kinds.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum
from typing import Final

import numpy as np

from bnash.env import constants as C
from bnash.env.encoding import Encoder
from bnash.env.featurize import NUM_FEATURES_2019, Featurizer2019
from bnash.env.layouts import Layout
from bnash.env.state import BatchState


class Observation(StrEnum):
    """The observation kinds (the table above); a config's ``observation`` is one of them."""

    features = "features"  # bnash's compact features
    grid = "grid"  # the lossless grid planes
    featurize_2019 = "featurize_2019"  # the 2019 featurize_state without counter goals
    featurize_2019_counters = "featurize_2019_counters"  # the same with every counter a motion goal


OBSERVATION_KINDS: Final = tuple(kind.value for kind in Observation)
_COUNTER_GOALS: Final = {Observation.featurize_2019: "none", Observation.featurize_2019_counters: "all"}


def check_kind(kind: str, what: str = "observation") -> Observation:
    """``kind`` as an :class:`Observation`, else ValueError naming ``what`` and the kinds."""
    try:
        return Observation(kind)
    except ValueError:
        raise ValueError(f"{what} must be one of {list(OBSERVATION_KINDS)}, got {kind!r}") from None


def check_observation(expected: str, got: str, what: str) -> None:
    """Refuse ``what``, made for observations ``got``, where ``expected`` observations are given."""
    expected, got = str(expected), str(got)  # an Observation's repr would name its class
    if expected != got:
        raise ValueError(f"{what} was trained on {got!r} observations, but this run gives it {expected!r};"
                         f" retrain it with observation={expected!r} or use a model trained on {expected!r}")


class Observer:
    """Encodes batches of one layout as one observation kind.

    Attributes:
        shape: one player's observation shape; ``encode`` returns ``(B, 2, *shape)``.
        dtype: float32, or uint8 for ``grid``.
    """

    def __init__(self, layout: Layout, kind: str, horizon_steps: int = C.DEFAULT_HORIZON_STEPS) -> None:
        self.kind = check_kind(kind)
        self.layout = layout
        encode: Callable[..., np.ndarray]
        if self.kind in _COUNTER_GOALS:
            featurizer = Featurizer2019(layout, _COUNTER_GOALS[self.kind])  # type: ignore[arg-type]
            self.shape: tuple[int, ...] = (NUM_FEATURES_2019,)
            encode = featurizer.features
        else:
            encoder = Encoder(layout, horizon_steps)
            self.shape = (encoder.num_features,) if kind == "features" else encoder.grid_shape
            encode = encoder.features if kind == "features" else encoder.grid
        self._encode = encode
        self.dtype = np.dtype(np.uint8 if kind == "grid" else np.float32)

    @property
    def bounds(self) -> tuple[float, float]:
        """Bounds of every entry, for an observation space."""
        if self.kind == "grid":
            return 0.0, float(max(C.COOK_TIME_TICKS, C.ONIONS_PER_SOUP))  # cook ticks left is the largest
        if self.kind == "features":
            return -1.0, 1.0
        # Raw cell deltas and positions, onion counts and cook ticks.
        span = float(max(self.layout.width, self.layout.height, C.COOK_TIME_TICKS))
        return -span, span

    def encode(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray:
        """``(B, 2, *shape)``: player i's view at ``[:, i]``; writes into ``out`` if given."""
        return self._encode(state, out=out)


def observation_shape(layout: Layout, kind: str) -> tuple[int, ...]:
    """One player's observation shape for ``kind`` on ``layout``."""
    return Observer(layout, kind).shape
