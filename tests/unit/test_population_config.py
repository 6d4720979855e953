"""Issue 22's configs: the bias and type-set files compose, bad biases and snapshot points are
refused, and the pipeline's population stages chain their files seed by seed."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from bnash import config
from bnash.bayes_nash.type_set import TypeSpec, load_types
from bnash.cli import CONF_DIR
from bnash.pipeline import stage_configs, stages_to_run
from bnash.players import shipped_names
from bnash.policies.registry import is_model_name, shipped_path


def _compose(name: str, overrides: list[str]) -> object:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return OmegaConf.to_object(compose(config_name=name, overrides=overrides))


@pytest.mark.parametrize("bias", sorted(p.stem for p in (Path(CONF_DIR) / "bias").glob("*.yaml")))
def test_every_bias_file_composes_into_train_sp(bias: str) -> None:
    cfg = _compose("train_sp", [f"bias={bias}"])
    assert isinstance(cfg, config.PPOTrainConfig) and cfg.bias.name == bias
    assert cfg.bias.active == (bias != "none")


def test_the_type_sets_compose_and_name_the_models_they_need() -> None:
    cfg = _compose("evaluate", ["+types=population_human_data"])
    assert isinstance(cfg, config.EvaluateConfig)
    needed = shipped_names(cfg.agent)
    assert {"br_ppo_bias_server", "ppo_bias_server", "ppo_sp_at600k", "bc", "ppo_bc"} <= set(needed)
    assert _compose("evaluate", ["+types=paper"]).agent.types == ["ppo_sp", "ppo_noop0.75"]  # type: ignore[attr-defined]


@pytest.mark.parametrize("type_set", sorted(p.stem for p in (Path(CONF_DIR) / "types").glob("*.yaml")))
def test_every_type_set_loads_on_every_shipped_cramped_room_seed(type_set: str) -> None:
    """The types sweep ranges over these files: each composes, its types load (every policy
    history-free with an action distribution) for training seed 0, and every model file they need
    is shipped for seeds 0-4."""
    cfg = _compose("evaluate", [f"+types={type_set}"])
    assert isinstance(cfg, config.EvaluateConfig)
    specs = [t if isinstance(t, str) else TypeSpec(**t) for t in cfg.agent.types]
    types = load_types(specs, "cramped_room", 0)  # loads and checks every policy (seed 0's)
    assert [t.name for t in types] == [s if isinstance(s, str) else s.name for s in specs]
    for seed in range(1, 5):  # the other seeds: every model file the set needs is shipped
        missing = [n for n in shipped_names(cfg.agent) if not shipped_path(n, "cramped_room", seed).is_file()]
        assert not missing, f"seed {seed} lacks {missing}"


def test_population_models_resolve_by_seed_like_the_shipped_ones() -> None:
    for name in ("fcp", "ppo_sp_at600k", "ppo_sp_at0", "ppo_bias_server", "br_skill"):
        assert is_model_name(name)
        assert shipped_path(name, "cramped_room", 3).name == f"{name}_s3.pt"
    assert not is_model_name("fcp2") and not is_model_name("ppo_sp_atmiddle")


def test_a_bias_on_an_unknown_event_and_bad_snapshot_points_are_refused() -> None:
    with pytest.raises(ValueError, match=r"bias 'x' rewards unknown event\(s\) \['teleport'\]; events are onion_pickup"):
        config.BiasConfig(name="x", reward={"teleport": 1.0})
    with pytest.raises(ValueError, match="snapshot_at must list env steps >= 0"):
        config.PPOTrainConfig(snapshot_at=[-1])
    with pytest.raises(ValueError, match="snapshot_at repeats a point"):
        config.PPOTrainConfig(snapshot_at=[5, 5])


def test_population_stages_chain_their_files_and_skip_finished_members(tmp_path: Path) -> None:
    cfg = _compose("pipeline", ["population.enabled=true", "seeds=[0,1]", f"models_root={tmp_path / 'm'}",
                                f"run_root={tmp_path / 'r'}"])
    assert isinstance(cfg, config.PipelineConfig)
    models = tmp_path / "m" / "cramped_room"
    stages = stage_configs(cfg, 1)
    fcp = stages["fcp"]
    assert fcp.partner.kind == "population" and len(fcp.partner.population) == 15  # 5 seeds x 3 levels
    assert str(models / "ppo_sp_at600k_s4.pt") in fcp.partner.population and fcp.init_from == str(models / "ppo_sp_s1.pt")
    assert stages["snapshots"].train.total_env_steps == 600_000 and stages["snapshots"].export_path is None
    assert [b.name for b in stages["biased"]] == [f"ppo_bias_{b}" for b in cfg.population.biases]
    assert stages["biased"][0].bias.reward == cfg.population.bias_defs["onion_fetcher"].reward
    br = {b.name: b for b in stages["br"]}
    assert br["br_ppo_bias_server"].partner.population == [str(models / "ppo_bias_server_s1.pt")]
    # A member whose model exists is left out of its stage; the stage runs while any is missing.
    models.mkdir(parents=True)
    (models / "ppo_bias_server_s1.pt").write_bytes(b"")
    stages = stage_configs(cfg, 1)
    assert "ppo_bias_server" not in [b.name for b in stages["biased"]] and "biased" in stages_to_run(cfg, stages)
    cfg.population.enabled = False
    assert "fcp" not in stage_configs(cfg, 1) and "fcp" not in stages_to_run(cfg, stage_configs(cfg, 1))
