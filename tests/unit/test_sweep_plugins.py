"""bnash's sweep plug-ins: the bnash_basic sweeper's up-front check (one composition per choice of
config groups, and as strict as Hydra's basic sweeper, which composes every job), and the Ray
launcher's JobComposer (the same configs as Hydra's composition, made from a copy)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from hydra.types import RunMode
from hydra.utils import get_class
from omegaconf import DictConfig

CONF = Path(__file__).resolve().parents[2] / "conf"


class CountingLoader:
    """Hydra's config loader, counting its full compositions of a sweep job."""

    def __init__(self, loader: Any) -> None:
        self.loader, self.compositions = loader, 0
        self.repository = loader.repository

    def load_sweep_config(self, master_config: DictConfig, sweep_overrides: list[str]) -> DictConfig:
        self.compositions += 1
        return self.loader.load_sweep_config(master_config=master_config, sweep_overrides=sweep_overrides)


@pytest.fixture
def hydra_app() -> Iterator[tuple[Any, DictConfig]]:
    """Hydra's config loader for bnash evaluate, and the config of a multirun."""
    import bnash.cli  # noqa: F401 - registers the commands' structured configs

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="evaluate"):
        hydra = GlobalHydra.instance().hydra
        assert hydra is not None
        config = hydra.compose_config("evaluate", ["+sweep=smoke"], run_mode=RunMode.MULTIRUN,
                                      with_log_configuration=False)
        yield hydra.config_loader, config


@pytest.fixture
def sweeper(hydra_app: tuple[Any, DictConfig]) -> tuple[Any, CountingLoader]:
    """The bnash_basic sweeper, set up as Hydra sets it up, with a loader that counts compositions."""
    hydra_loader, config = hydra_app
    loader = CountingLoader(hydra_loader)
    # The class as Hydra's plugin scan left it: the scan runs each plugin module anew.
    swept = get_class("hydra_plugins.bnash_sweeper.sweeper.BnashBasicSweeper")(max_batch_size=None, params=None)
    swept.config, swept.config_loader, swept.hydra_context = config, loader, None
    return swept, loader


def _jobs(horizons: list[str], env: str | None = None) -> list[list[str]]:
    base = ["agent.kind=policy"] + ([f"env={env}"] if env else [])
    return [[*base, f"agent.policy={p}", f"env.horizon_steps={h}"] for p in ("random", "stay") for h in horizons]


def test_value_overrides_compose_once(sweeper: tuple[Any, CountingLoader]) -> None:
    swept, loader = sweeper
    swept.validate_batch_is_legal(_jobs([str(h) for h in range(20, 70)]))  # 100 jobs
    assert loader.compositions == 1


def test_each_choice_of_config_groups_composes_once(sweeper: tuple[Any, CountingLoader]) -> None:
    swept, loader = sweeper
    swept.validate_batch_is_legal(_jobs(["20", "30"], "cramped_room") + _jobs(["20", "30"], "coordination_ring"))
    assert loader.compositions == 2


def test_a_bad_value_late_in_the_batch_is_refused(sweeper: tuple[Any, CountingLoader]) -> None:
    swept, loader = sweeper
    with pytest.raises(ConfigCompositionException, match="abc"):
        swept.validate_batch_is_legal(_jobs([str(h) for h in range(20, 60)] + ["abc"]))
    assert loader.compositions == 2  # the first job, then Hydra's own composition of the bad one


def test_an_unknown_key_is_refused(sweeper: tuple[Any, CountingLoader]) -> None:
    swept, _ = sweeper
    jobs = [*_jobs(["20"]), ["agent.kind=policy", "agent.policy=stay", "env.no_such_key=1"]]
    with pytest.raises(ConfigCompositionException, match="no_such_key"):
        swept.validate_batch_is_legal(jobs)


def test_copied_compositions_are_hydras(hydra_app: tuple[Any, DictConfig]) -> None:
    from hydra_plugins.bnash_ray_launcher.composer import JobComposer
    from omegaconf import OmegaConf

    loader, config = hydra_app
    composer = JobComposer(loader, config, checks=0)  # no self-check: every later job of a kind is a copy
    jobs = _jobs(["20", "31"], "cramped_room") + _jobs(["20", "31"], "coordination_ring") + _jobs(["44"])
    for job in jobs:
        copied = OmegaConf.to_container(composer(job))
        assert copied == OmegaConf.to_container(loader.load_sweep_config(config, job)), job
    assert composer.full_compositions == 3  # the first job of each choice of env


def test_additions_are_composed_in_full(hydra_app: tuple[Any, DictConfig]) -> None:
    from hydra_plugins.bnash_ray_launcher.composer import JobComposer

    loader, config = hydra_app
    composer = JobComposer(loader, config, checks=0)
    for tag in ("a", "b", "c"):
        assert composer(["+note=" + tag]).note == tag
    assert composer.full_compositions == 3
