"""Observation kinds: one name per encoding of a state, and the one place that maps names to encoders.

=========================== ==================== ==============================================
kind                        shape (one player)   encoding
=========================== ==================== ==============================================
``features``                ``(F,)`` float32     bnash's compact features (``compact_features``)
``grid``                    ``(22, h, w)`` uint8 the lossless grid (``lossless_grid``)
``featurize_2019``          ``(96,)`` float32    the 2019 ``featurize_state`` (``featurize_2019``),
                                                 no counter goals, as the 2019 human models
``featurize_2019_counters`` ``(96,)`` float32    the same with every counter a motion goal
=========================== ==================== ==============================================

A policy file names its kind (``EncodingSpec.observation``), so a policy always encodes what it
was trained on; :func:`check_observation` turns a mismatch into an error naming both kinds. The
kinds are names, not module paths: moving an encoder's module leaves every policy file valid.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum
from typing import Final, Protocol

import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.env.observations.compact_features import CompactFeatures
from bnash.env.observations.featurize_2019 import Featurizer2019
from bnash.env.observations.lossless_grid import LosslessGrid
from bnash.env.state import BatchState


class Encoding(Protocol):
    """What every encoder offers: one player's shape and the batched encoding."""

    @property
    def shape(self) -> tuple[int, ...]: ...

    def encode(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray: ...


class Observation(StrEnum):
    """The observation kinds (the table above); a config's ``observation`` is one of them."""

    features = "features"  # bnash's compact features
    grid = "grid"  # the lossless grid planes
    featurize_2019 = "featurize_2019"  # the 2019 featurize_state without counter goals
    featurize_2019_counters = "featurize_2019_counters"  # the same with every counter a motion goal


# kind -> encoder of (layout, horizon_steps); the 2019 features have no time feature.
_ENCODERS: Final[dict[Observation, Callable[[Layout, int], Encoding]]] = {
    Observation.features: CompactFeatures,
    Observation.grid: LosslessGrid,
    Observation.featurize_2019: lambda layout, _: Featurizer2019(layout, "none"),
    Observation.featurize_2019_counters: lambda layout, _: Featurizer2019(layout, "all"),
}
OBSERVATION_KINDS: Final = tuple(kind.value for kind in Observation)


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
        encoder = _ENCODERS[self.kind](layout, horizon_steps)
        self.shape: tuple[int, ...] = encoder.shape
        self._encode = encoder.encode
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
