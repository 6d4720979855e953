"""bnash crossplay: the matrix of every agent with every partner, its files and MLflow run, the
blank cells of missing models, and bad input stopped before any work."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import ray

from bnash import tracking
from bnash.cli import CONF_DIR, main
from bnash.config import CrossplayConfig, PlayerConfig
from bnash.evaluate.crossplay import OUTPUT_FILES, missing_models
from bnash.evaluate.harness import evaluate_pairing
from bnash.players import Player
from bnash.policies.registry import shipped_path

pytestmark = pytest.mark.slow

HORIZON = 60  # long enough for PPO_SP to deliver soups
BN = "{name:BN,kind:bayes_nash,types:[ppo_sp,ppo_noop0.75],bayes_nash:{k:2,plan_steps:4}}"


def _models(root: Path, *names: str) -> Path:
    """A models folder holding only seed 0 of ``names``: what the test finds does not change as
    more seeds are shipped."""
    folder = root / "cramped_room"
    folder.mkdir(parents=True)
    for name in names:
        shutil.copy(shipped_path(name, "cramped_room"), folder)
    return root


def _crossplay(tmp_path: Path, capsys, *overrides: str) -> tuple[dict, list[str]]:
    main(["crossplay", f"env.horizon_steps={HORIZON}", f"output_dir={tmp_path / 'out'}",
          f"tracking.root={tmp_path / 'mlruns'}", f"hydra.run.dir={tmp_path / 'h'}", *overrides])
    lines = capsys.readouterr().out.strip().splitlines()
    return json.loads(lines[-1]), lines[:-1]


def test_a_tiny_crossplay_on_ray_matches_direct_pairings(tmp_path: Path, capsys) -> None:
    models = _models(tmp_path / "models", "ppo_sp", "bc", "ppo_noop0.75")
    line, _ = _crossplay(tmp_path, capsys, f"agents=[{{name:PPO_SP,policy:ppo_sp}},{{name:BC,policy:bc}},{BN}]",
                         "extra_partners=[{name:stay,policy:stay}]", "seeds=[0,1]", "episodes_per_seed=2",
                         f"models_root={models}", "fallback_model_seed=0", "parallel=true", "ray.num_cpus=2")
    assert not ray.is_initialized()  # the command's own Ray session has ended
    agents, partners = ["PPO_SP", "BC", "BN"], ["PPO_SP", "BC", "BN", "stay"]
    assert line["model_seeds"] == [0] and line["missing"] == []
    assert line["fallback"] == {"PPO_SP": [1], "BC": [1], "BN": [1]}  # stay has no model to fall back from
    assert line["PPO_SP/PPO_SP"]["mean"] > 0
    out = tmp_path / "out"
    saved = json.loads((out / "crossplay.json").read_text())
    assert (saved["agents"], saved["partners"]) == (agents, partners)
    assert np.array(saved["mean"], dtype=float).shape == (3, 4)
    # A cell is the harness's pairing of the same players and seeds, wherever it ran.
    cells = {(c["agent"], c["partner"]): c for c in saved["cells"]}
    for a in agents:  # the JSON line is the saved table's, and each cell's mean its per-seed means' mean
        for p in partners:
            assert line[f"{a}/{p}"]["mean"] == pytest.approx(np.mean(list(cells[a, p]["per_seed"].values())))
    players = {"PPO_SP": PlayerConfig(name="PPO_SP", policy="ppo_sp"), "BC": PlayerConfig(name="BC", policy="bc"),
               "BN": PlayerConfig(name="BN", kind="bayes_nash", types=["ppo_sp", "ppo_noop0.75"])}
    players["BN"].bayes_nash.k, players["BN"].bayes_nash.plan_steps = 2, 4
    for a, p in [("BN", "BC"), ("BC", "PPO_SP"), ("PPO_SP", "BN")]:
        direct = evaluate_pairing(Player(players[a], str(models), 0), Player(players[p], str(models), 0),
                                  "cramped_room", [0, 1], 1, HORIZON)
        assert cells[a, p]["per_seed"] == {str(s): m for s, m in direct.per_seed_means().items()}
        assert cells[a, p]["mean"] == pytest.approx(direct.summary()[0])
    table = (out / "crossplay.md").read_text()
    assert "| agent ↓ partner → | PPO_SP | BC | BN | stay |" in table and "Fallback:" in table
    assert (out / "crossplay.png").stat().st_size > 10_000
    tracking.configure(tmp_path / "mlruns")
    (run,) = tracking.search_runs("bnash-crossplay", root=tmp_path / "mlruns")
    assert run.info.status == "FINISHED" and run.data.tags["kind"] == "crossplay"
    params = run.data.params
    assert params["agents.0.name"] == "PPO_SP" and params["agents.2.bayes_nash.k"] == "2"
    assert params["extra_partners.0.policy"] == "stay"
    assert (params["env.layout"], params["seeds"], params["episodes_per_seed"], params["cpus_per_cell"]) == (
        "cramped_room", "[0, 1]", "2", "1.0")
    assert run.data.metrics["crossplay/BN/stay/sparse_return"] == pytest.approx(line["BN/stay"]["mean"], abs=0.01)
    stored = Path(run.info.artifact_uri.removeprefix("file://"))
    assert sorted(f.name for f in stored.iterdir()) == sorted(OUTPUT_FILES)


def test_a_cell_whose_models_are_missing_stays_blank_and_the_others_run(tmp_path: Path, capsys) -> None:
    models = _models(tmp_path / "models", "ppo_sp")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "crossplay.md").write_text("an earlier crossplay")
    # fallback_model_seed=0 plays seed 0's PPO_SP for episode seed 1; BC has no seed 0 to fall back to.
    line, printed = _crossplay(tmp_path, capsys, "agents=[{name:PPO_SP,policy:ppo_sp},{name:BC,policy:bc}]",
                               "extra_partners=[{name:stay,policy:stay}]", "seeds=[0,1]", "episodes_per_seed=2",
                               f"models_root={models}", "fallback_model_seed=0", "parallel=false", "overwrite=true")
    message = (f"BC: model seed 0 on cramped_room is missing {models / 'cramped_room' / 'bc_s0.pt'}; train it with"
               " `bnash pipeline layout=cramped_room seeds=[0]`")
    assert any(p.startswith(f"bnash crossplay: {message}") and "its 4 cells stay blank" in p for p in printed), printed
    assert [k for k, v in line.items() if "/" in k and v is None] == ["PPO_SP/BC", "BC/PPO_SP", "BC/BC", "BC/stay"]
    assert line["PPO_SP/PPO_SP"]["mean"] > 0 and line["PPO_SP/stay"] is not None and line["missing"] == ["BC"]
    out = tmp_path / "out"
    table = (out / "crossplay.md").read_text()
    assert "| BC |  |  |  |" in table and f"Blank: the cells of BC. {message}" in table
    assert "Fallback:" in table and "PPO_SP (episode seeds [1])" in table
    rows = {(r["agent"], r["partner"]): r for r in csv.DictReader((out / "crossplay.csv").open())}
    assert rows["BC", "stay"]["mean"] == "" and message in rows["BC", "stay"]["missing"]
    assert float(rows["PPO_SP", "stay"]["mean"]) >= 0
    assert json.loads((out / "crossplay.json").read_text())["mean"][1] == [None, None, None]
    # Without the fallback, episode seed 1 has no models at all: the harness's message for seed 1.
    strict = Player(PlayerConfig(name="PPO_SP", policy="ppo_sp"), str(models))
    assert "model seed 1 on cramped_room is missing" in str(missing_models(strict, "cramped_room", [0, 1]))


def _fails(args: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as err:
        main(args)
    text = str(err.value)
    assert text.startswith("bnash crossplay: ") and message in text, text
    assert "\n" not in text.strip() and "Traceback" not in text


def test_bad_crossplay_input_is_one_line_before_any_work(tmp_path: Path) -> None:
    (tmp_path / "done").mkdir()
    (tmp_path / "done" / "crossplay.json").write_text("{}")
    cases = [
        (["episodes_per_seed=3"], "episodes_per_seed must be an even number >= 2 (half in each position), got 3"),
        (["seeds=[]"], "seeds is empty"),
        (["agents=[]"], "agents is empty: give at least one player"),
        (["agents=[{name:A,policy:ppo_sp},{name:A,policy:bc}]"], "player names must differ, ['A'] stand twice"),
        (["agents=[{name:A,policy:no_such_agent}]"], "unknown policy 'no_such_agent'"),
        (["agents=[{name:A,kind:bayes_nash,bayes_nash:{k:0}}]"], "k must be >= 1, got 0"),
        (["env.layout=atlantis"], "unknown layout 'atlantis'"),
        (["cpus_per_cell=0"], "cpus_per_cell must be a positive number of Ray CPUs, got 0.0"),
        (["ray.num_cpus=0"], "ray.num_cpus must be at least 1"),
        ([f"models_root={tmp_path / 'none'}", "fallback_model_seed=null", "agents=[{name:A,policy:ppo_sp}]",
          "extra_partners=[]"], "no cell can run, every agent or partner lacks models: A: model seed 0 on cramped_room"),
        ([f"output_dir={tmp_path / 'done'}"], "already holds crossplay.json of an earlier crossplay: overwrite=true"),
    ]
    for overrides, message in cases:
        where = [] if any(o.startswith("output_dir=") for o in overrides) else [f"output_dir={tmp_path / 'out'}"]
        args = ["crossplay", "parallel=false", *where, f"hydra.run.dir={tmp_path / 'h'}",
                f"tracking.root={tmp_path / 'mlruns'}", *overrides]
        _fails(args, message)
    assert not ray.is_initialized()
    assert not (tmp_path / "mlruns").exists() and not (tmp_path / "out").exists()  # nothing ran, nothing logged
    assert (tmp_path / "done" / "crossplay.json").read_text() == "{}"


def test_the_default_crossplay_config_composes_typed() -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3", job_name="crossplay"):
        cfg = OmegaConf.to_object(compose("crossplay"))
    assert isinstance(cfg, CrossplayConfig) and all(isinstance(p, PlayerConfig) for p in cfg.agents)
    names = [p.name for p in cfg.agents]
    assert names[:2] == ["PPO_SP", "PPO_noop0"] and len(names) == len(set(names)) == 13 and "FCP" in names
    assert [p.name for p in cfg.extra_partners] == ["random", "stay"]
    bayes = {p.name: p.types for p in cfg.agents if p.kind == "bayes_nash"}
    assert bayes["Bayes-Nash"] == ["ppo_sp", "ppo_noop0.75"] and bayes["Bayes-Nash_human"] == ["ppo_bc", "ppo_noop0.75"]
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3", job_name="crossplay"):
        population = OmegaConf.to_object(compose("evaluate", overrides=["+types=population"])).agent.types
    assert bayes["Bayes-Nash_population"] == population  # the same types as conf/types/population.yaml
    assert (cfg.env.layout, cfg.seeds, cfg.fallback_model_seed, cfg.parallel) == ("cramped_room", [0, 1, 2, 3, 4], None, True)
