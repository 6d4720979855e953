"""Typed config schemas for the Hydra apps, registered in Hydra's ConfigStore.

Each YAML file under ``conf/`` starts from one of these schemas (``defaults: [<schema>, _self_]``),
so Hydra checks types and keys. Entry points turn the composed config into these dataclasses with
``OmegaConf.to_object`` and hand them to library code, which never sees a ``DictConfig``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore

from bnash.env.layouts import STUDY_LAYOUTS


@dataclass
class DataFetchConfig:
    """``bnash data fetch``: obtain the 2019 human-human trials and build the cache."""

    data_dir: str = "data"  # folder of the human-data cache (BNASH_DATA_DIR overrides in conf/)
    source_path: str | None = None  # a local overcooked_ai-1.1.0.tar.gz or folder of the pickles; None downloads
    layouts: list[str] = field(default_factory=lambda: list(STUDY_LAYOUTS))  # layouts to convert


@dataclass
class DataReplayConfig:
    """``bnash data replay``: replay every logged transition through the simulator."""

    data_dir: str = "data"  # folder of the human-data cache
    layouts: list[str] = field(default_factory=lambda: list(STUDY_LAYOUTS))  # layouts to replay
    splits: list[str] = field(default_factory=lambda: ["train", "test"])  # splits to replay


def register_configs() -> None:
    """Register every schema under its name, for the ``defaults`` lists in ``conf/``."""
    cs = ConfigStore.instance()
    cs.store(name="data_fetch_schema", node=DataFetchConfig)
    cs.store(name="data_replay_schema", node=DataReplayConfig)
