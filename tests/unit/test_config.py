"""Every primary config composes against its schema, and converts to typed objects all the way down."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from bnash import config
from bnash.bayes_nash.planner import LeafValue
from bnash.cli import CONF_DIR
from bnash.study.schema import StudyCommandConfig

SCHEMAS = {
    "data_fetch": config.DataFetchConfig, "data_replay": config.DataReplayConfig, "train_sp": config.PPOTrainConfig,
    "train_ppo_bc": config.PPOTrainConfig, "train_noop": config.PopulationConfig,
    "train_partners": config.TrainPartnersConfig, "train_bc": config.BCTrainConfig, "evaluate": config.EvaluateConfig,
    "experiment": config.ExperimentConfig, "pipeline": config.PipelineConfig, "play": config.PlayConfig,
    "crossplay": config.CrossplayConfig, "tracking_serve": config.TrackingServeConfig, "study": StudyCommandConfig,
}


def _compose(name: str, overrides: list[str] | None = None) -> object:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name=name, overrides=overrides or [])
    return OmegaConf.to_object(cfg)


def test_every_primary_config_has_a_schema() -> None:
    assert sorted(p.stem for p in Path(CONF_DIR).glob("*.yaml")) == sorted(SCHEMAS)


def test_tracking_serve_refuses_a_port_that_is_not_one() -> None:
    with pytest.raises(ValueError, match="port 70000"):
        _compose("tracking_serve", ["port=70000"])


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_each_primary_config_composes_into_its_schema(name: str) -> None:
    assert isinstance(_compose(name), SCHEMAS[name])


def test_the_experiments_players_are_typed_without_retyping() -> None:
    exp = _compose("experiment", ["experiment=smoke", "bayes_nash.leaf_value=none"])
    assert isinstance(exp, config.ExperimentConfig)
    agents = [a for condition in exp.conditions.values() for a in condition.agents]
    assert len(agents) == 6 and all(isinstance(a, config.PlayerConfig) for a in agents)
    assert {a.kind for a in agents} == {config.PlayerKind.policy, config.PlayerKind.bayes_nash}
    assert all(isinstance(p, config.PlayerConfig) for p in exp.partners.values())
    assert (exp.bayes_nash.k, exp.bayes_nash.plan_steps, exp.bayes_nash.leaf_value) == (2, 4, LeafValue.none)
    pipeline = _compose("pipeline", ["experiment.bayes_nash.k=2"])
    assert isinstance(pipeline, config.PipelineConfig) and pipeline.experiment.bayes_nash.k == 2
    assert all(isinstance(a, config.PlayerConfig) for c in pipeline.experiment.conditions.values() for a in c.agents)


def test_the_crossplay_players_are_typed_without_retyping() -> None:
    cross = _compose("crossplay", ["agents=[{name:A,policy:bc},{name:B,kind:bayes_nash,bayes_nash:{k:2}}]",
                                   "extra_partners=[{name:stay,policy:stay}]"])
    assert isinstance(cross, config.CrossplayConfig)
    assert all(isinstance(p, config.PlayerConfig) for p in [*cross.agents, *cross.extra_partners])
    assert [p.kind for p in cross.agents] == [config.PlayerKind.policy, config.PlayerKind.bayes_nash]
    assert cross.agents[1].bayes_nash.k == 2 and cross.extra_partners[0].policy == "stay"


@pytest.mark.parametrize("ablation", sorted(p.stem for p in (Path(CONF_DIR) / "ablation").glob("*.yaml")))
def test_each_ablation_composes_onto_the_evaluate_agent(ablation: str) -> None:
    cfg = _compose("evaluate", [f"+ablation={ablation}"])
    assert isinstance(cfg, config.EvaluateConfig) and cfg.agent.kind == config.PlayerKind.bayes_nash
