"""Each sweep job's config as Hydra's ``load_sweep_config`` composes it, in a few ms instead of 0.1-0.2 s.

Hydra composes a job's config from scratch: it copies its whole config repository and walks the
defaults tree again (0.1-0.2 s here), although the jobs of a sweep differ only in their overrides.
The driver composed one job in the time a short job ran, so that jobs waited on it to start and to
be collected. :class:`JobComposer` composes the first job of each *kind* in full, a kind being its
choices of config groups and the keys of its other overrides, and makes each later job of the kind
from a copy of it, as Hydra's composition does:

- the job's own values assigned as Hydra assigns them (``ConfigLoaderImpl._apply_overrides_to_config``,
  which checks each key and the type of each value): with the same keys, every value of the first
  job is replaced;
- ``hydra.overrides.task`` and ``hydra.job.override_dirname`` made from the job's overrides, as
  Hydra makes them.

It checks itself: the first ``checks`` jobs of each kind are composed both ways and compared, and
one difference turns the shortcut off for the rest of the sweep. Jobs that add or delete keys
(``+key=``, ``~key``) or override Hydra's own settings are always composed in full.

hydra-core is pinned (``pyproject.toml``): this module uses two of its private functions.
"""

import copy
import logging
from collections.abc import Sequence
from typing import Any

from hydra._internal.config_loader_impl import ConfigLoaderImpl, get_overrides_dirname
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


def is_group_choice(loader: Any, override: Override) -> bool:
    """Whether ``override`` picks a config group's option, by Hydra's own test (its defaults list)."""
    repository = getattr(loader, "repository", None)
    if repository is None:  # not Hydra's ConfigLoaderImpl: take every override as a group choice
        return True
    return bool(repository.group_exists(override.key_or_group)) and not isinstance(override.value(), dict)


class JobComposer:
    """Sweep jobs' configs, composed in full once per kind of job and copied after (module docstring).

    Args:
        loader: Hydra's config loader.
        master: the sweep's own config (the launcher's ``config``).
        checks: how many copied compositions of each kind are compared with Hydra's own.
    """

    def __init__(self, loader: Any, master: DictConfig, checks: int = 2) -> None:
        self.loader, self.master, self.checks = loader, master, checks
        self.parser = OverridesParser.create()
        self.first: dict[tuple[Any, ...], DictConfig] = {}  # the first job of each kind, composed in full
        self.checked: dict[tuple[Any, ...], int] = {}
        self.enabled = True
        self.full_compositions = 0

    def full(self, overrides: Sequence[str]) -> DictConfig:
        """Hydra's own composition of the job."""
        self.full_compositions += 1
        return self.loader.load_sweep_config(self.master, list(overrides))

    def __call__(self, overrides: Sequence[str]) -> DictConfig:
        parsed = self.parser.parse_overrides(list(overrides))
        if not self.enabled or any(o.is_hydra_override() for o in parsed):
            return self.full(overrides)
        groups = tuple(o.input_line for o in parsed if is_group_choice(self.loader, o))
        values = [o for o in parsed if o.input_line not in groups]
        if any(o.is_add() or o.is_force_add() or o.is_delete() for o in values):
            return self.full(overrides)
        kind = (groups, tuple(o.key_or_group for o in values))
        first = self.first.get(kind)
        if first is None:
            composed = self.full(overrides)
            self.first[kind] = copy.deepcopy(composed)
            return composed
        copied = self._copied(first, values, parsed)
        if self.checked.get(kind, 0) < self.checks:
            composed = self.full(overrides)
            if OmegaConf.to_container(copied) != OmegaConf.to_container(composed):
                log.warning("bnash launcher: a copied composition differs from Hydra's for %s; every job is composed"
                            " in full from here on", " ".join(overrides))
                self.enabled = False
            self.checked[kind] = self.checked.get(kind, 0) + 1
            return composed
        return copied

    def _copied(self, first: DictConfig, values: list[Override], overrides: list[Override]) -> DictConfig:
        """``first`` with ``values`` assigned, and Hydra's record of the job's ``overrides`` (all of
        them, group choices too, in their order), as in its composition."""
        config = copy.deepcopy(first)
        ConfigLoaderImpl._apply_overrides_to_config(values, config)
        job = config.hydra.job
        config.hydra.overrides.task = [o.input_line for o in overrides]
        job.override_dirname = get_overrides_dirname(overrides=overrides, kv_sep=job.config.override_dirname.kv_sep,
                                                     item_sep=job.config.override_dirname.item_sep,
                                                     exclude_keys=job.config.override_dirname.exclude_keys)
        return config
