"""``hydra/sweeper=bnash_basic``: Hydra's basic sweeper, with a check of its batches that scales.

Before a batch runs, Hydra's ``BasicSweeper`` composes the config of every job in it, so that a bad
override stops the sweep before any job starts. A composition takes 0.1-0.2 s here (Hydra copies
its whole config repository each time), so a 1,000-job sweep spent minutes composing before its
first job. This sweeper expands and runs the jobs exactly as ``BasicSweeper`` does, and checks
them as strictly at a fraction of the cost:

- one full composition per distinct choice of config groups (``agent=...``, ``+sweep=...``);
- every other override of every job assigned, once per distinct value, to that composition, the
  way Hydra's composition applies it (``ConfigLoaderImpl._apply_overrides_to_config``), which checks
  the key and the value's type;
- any job whose override that assignment refuses composed in full by Hydra, which alone decides,
  and raises, as ``BasicSweeper`` would.

Each job is still composed in full by the launcher when it is submitted. As with the launcher, no
``from __future__ import annotations``: Hydra's plugin scanner imports this module.
"""

import copy
import logging
from collections.abc import Sequence
from dataclasses import dataclass

from hydra._internal.config_loader_impl import ConfigLoaderImpl
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra_plugins.bnash_ray_launcher.composer import is_group_choice
from omegaconf import DictConfig

log = logging.getLogger(__name__)


@dataclass
class BnashBasicSweeperConf:
    """``hydra/sweeper=bnash_basic``: the settings of Hydra's basic sweeper."""

    _target_: str = "hydra_plugins.bnash_sweeper.sweeper.BnashBasicSweeper"
    max_batch_size: int | None = None
    params: dict[str, str] | None = None


ConfigStore.instance().store(group="hydra/sweeper", name="bnash_basic", node=BnashBasicSweeperConf, provider="bnash")


class BnashBasicSweeper(BasicSweeper):
    """Hydra's basic sweeper whose up-front check composes once per choice of config groups."""

    def validate_batch_is_legal(self, batch: Sequence[Sequence[str]]) -> None:
        context = getattr(self, "hydra_context", None)
        loader = context.config_loader if context is not None else self.config_loader
        assert loader is not None and self.config is not None
        parser = OverridesParser.create()
        composed: dict[tuple[str, ...], DictConfig] = {}  # group choices -> a composition and a scratch copy
        scratch: dict[tuple[str, ...], DictConfig] = {}
        checked: set[tuple[tuple[str, ...], str]] = set()
        for overrides in batch:
            parsed = parser.parse_overrides(list(overrides))
            groups = tuple(o.input_line for o in parsed if is_group_choice(loader, o))
            if groups not in composed:
                composed[groups] = loader.load_sweep_config(master_config=self.config, sweep_overrides=list(overrides))
                scratch[groups] = copy.deepcopy(composed[groups])
                checked.update((groups, o.input_line) for o in parsed)
                continue
            for override in parsed:
                if (groups, override.input_line) in checked or override.input_line in groups:
                    continue
                if not _assignable(override, composed[groups], scratch[groups]):
                    # Hydra's own composition decides: it raises for a job that cannot be composed.
                    loader.load_sweep_config(master_config=self.config, sweep_overrides=list(overrides))
                    break
                checked.add((groups, override.input_line))


def _assignable(override: Override, composed: DictConfig, scratch: DictConfig) -> bool:
    """Whether Hydra's composition would accept ``override`` on ``composed``: a plain assignment is
    tried on ``scratch`` (values overwrite one another there), an addition or deletion on a copy."""
    plain = not (override.is_add() or override.is_force_add() or override.is_delete())
    target = scratch if plain else copy.deepcopy(composed)
    try:
        ConfigLoaderImpl._apply_overrides_to_config([override], target)
    except Exception:  # Hydra raises several types; the full composition says which, and why
        return False
    return True
