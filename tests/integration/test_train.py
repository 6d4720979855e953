"""PPO training end to end with tiny budgets on a local 2-CPU Ray: runs, exports, MLflow, resume."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import ray
import torch
from budgets import TINY_PPO

from bnash import tracking
from bnash.cli import main
from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations.compact_features import num_features
from bnash.env.state import start_state
from bnash.policies.artifact import EncodingSpec, load_policy, save_policy
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.runtime.ray_session import start_local_ray
from bnash.train.module import FrozenPartnerModule

pytestmark = pytest.mark.slow

TINY = [*TINY_PPO, "checkpoint_every_iterations=1"]


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    session = start_local_ray(2, str(tmp_path_factory.mktemp("ray")), log_to_driver=False)
    yield
    session.stop()


@pytest.fixture(scope="module")
def sp_policy_file(tmp_path_factory) -> Path:
    """An untrained PPO_SP-shaped policy file: a valid partner for the population tests."""
    layout = load_layout("cramped_room")
    torch.manual_seed(0)
    net = PolicyNet(NetSpec("features", (num_features(layout),)))
    path = tmp_path_factory.mktemp("models") / "ppo_sp_s0.pt"
    return save_policy(path, net, EncodingSpec("features", "cramped_room"), name="ppo_sp", kind="ppo_sp")


def _runs(root: Path, experiment: str = "bnash-train"):
    tracking.configure(root)
    return tracking.search_runs(experiment, root=root)


def test_one_iteration_of_train_sp_logs_a_run_and_exports_a_loadable_policy(local_ray, tmp_path: Path) -> None:
    export = tmp_path / "models" / "ppo_sp_s0.pt"
    main(["train", "sp", *TINY, f"tracking.root={tmp_path / 'mlruns'}", f"run_dir={tmp_path / 'run'}",
          f"export_path={export}", f"hydra.run.dir={tmp_path / 'hydra'}"])
    runs = _runs(tmp_path / "mlruns")
    assert len(runs) == 1
    run = runs[0]
    assert run.info.status == "FINISHED"
    assert run.data.params["config.env.layout"] == "cramped_room"
    assert "git_commit" in run.data.params and run.data.tags["kind"] == "ppo_sp"
    for name in ("train/sparse_return", "train/shaped_return", "train/env_steps_per_s", "train/entropy", "eval/sparse_return"):
        assert name in run.data.metrics, name
    policy = load_policy(export)
    assert policy.metadata["layout"] == "cramped_room" and policy.metadata["env_steps"] >= 400
    probs = policy.action_probs(start_state(load_layout("cramped_room"), 3), seat=1)
    assert probs.shape == (3, C.NUM_ACTIONS) and np.allclose(probs.sum(axis=1), 1.0)
    assert (tmp_path / "run" / "learning_curve.png").stat().st_size > 1000


def test_the_stock_rllib_runner_still_trains_and_a_checkpoint_keeps_its_runner(local_ray, tmp_path: Path) -> None:
    common = [*TINY, f"tracking.root={tmp_path / 'mlruns'}", f"run_dir={tmp_path / 'run'}", f"hydra.run.dir={tmp_path / 'h'}"]
    main(["train", "sp", *common, "train.runner=rllib", f"export_path={tmp_path / 'p.pt'}"])
    assert load_policy(tmp_path / "p.pt").metadata["env_steps"] >= 400
    with pytest.raises(SystemExit, match=r"was trained with train\.runner='rllib'"):
        main(["train", "sp", *common, "resume=true", "train.runner=batched"])


# Resume (after a SIGKILL, with checkpoint hashes, each step logged once): tests/integration/test_faults.py.


def test_population_trains_every_member_as_a_child_run(local_ray, tmp_path: Path, sp_policy_file: Path) -> None:
    main(["train", "noop", *TINY, f"partner_policy={sp_policy_file}", f"tracking.root={tmp_path / 'mlruns'}",
          f"run_dir={tmp_path / 'runs'}", f"export_dir={tmp_path / 'models'}", f"hydra.run.dir={tmp_path / 'h'}"])
    runs = _runs(tmp_path / "mlruns")
    parents = [r for r in runs if r.data.tags.get("kind") == "ppo_noop_population"]
    assert len(parents) == 1
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    assert sorted(r.info.run_name for r in children) == sorted(f"ppo_noop{p:g}" for p in (0, 0.25, 0.5, 0.75, 1))
    assert all(r.info.status == "FINISHED" for r in [*children, *parents])
    for p in (0, 0.25, 0.5, 0.75, 1):
        policy = load_policy(tmp_path / "models" / f"ppo_noop{p:g}_s0.pt")
        assert policy.metadata["noop_prob"] == p


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["env.layout=nowhere"], "unknown layout 'nowhere'; known layouts: "),
        (["train.total_env_steps=0"], "train.total_env_steps must be positive, got 0"),
        (["train.minibatch_size=5000", "train.train_batch_size=400"], "must not exceed"),
        (["train.runner=fast"], "Invalid value 'fast', expected one of [batched, rllib]"),
        (["resume=true", "run_dir=/nonexistent/run"], "progress.json does not exist"),
        (["partner.kind=fixed", "partner.policy=/nonexistent.pt"], "policy file '/nonexistent.pt' does not exist"),
    ],
)
def test_bad_config_fails_before_ray_starts(overrides: list[str], message: str, tmp_path: Path) -> None:
    was_running = ray.is_initialized()
    with pytest.raises(SystemExit) as err:
        main(["train", "sp", *overrides, f"hydra.run.dir={tmp_path}"])
    assert message in str(err.value)
    assert ray.is_initialized() == was_running


def test_bad_population_config_fails_fast(tmp_path: Path, sp_policy_file: Path) -> None:
    with pytest.raises(SystemExit, match=r"noop rate 1.5 in noop_probs is outside \[0, 1\]"):
        main(["train", "noop", "noop_probs=[0,1.5]", f"partner_policy={sp_policy_file}", f"hydra.run.dir={tmp_path}"])
    with pytest.raises(SystemExit, match="does not exist"):
        main(["train", "noop", "partner_policy=/nonexistent/ppo_sp.pt", f"hydra.run.dir={tmp_path}"])


def test_incompatible_checkpoint_names_the_file_and_why(local_ray, tmp_path: Path) -> None:
    common = [*TINY, f"tracking.root={tmp_path / 'mlruns'}", f"run_dir={tmp_path / 'run'}", f"hydra.run.dir={tmp_path / 'h'}"]
    main(["train", "sp", *common])
    with pytest.raises(SystemExit, match="incompatible: it was trained for layout 'cramped_room'"):
        main(["train", "sp", *common, "resume=true", "model.hidden=[32]"])


@pytest.mark.parametrize("noop_prob", [0.0, 0.5, 1.0])
def test_frozen_noop_partner_module_stays_at_rate_p(sp_policy_file: Path, noop_prob: float) -> None:
    """The RLlib partner module samples STAY at rate p on top of its base policy's own STAYs."""
    layout = load_layout("cramped_room")
    module = FrozenPartnerModule(
        observation_space=gym.spaces.Box(-1, 1, (num_features(layout),), np.float32),
        action_space=gym.spaces.Discrete(C.NUM_ACTIONS),
        inference_only=True,
        model_config={"policy_path": str(sp_policy_file), "noop_prob": noop_prob},
    )
    base = load_policy(sp_policy_file)
    obs = torch.from_numpy(base.observations(start_state(layout, 4000), seat=1))
    logits = module.forward_inference({"obs": obs})["action_dist_inputs"]
    torch.manual_seed(0)
    actions = torch.distributions.Categorical(logits=logits).sample().numpy()
    base_stay = base.action_probs(start_state(layout, 1), seat=1)[0, C.STAY]
    expected = noop_prob + (1 - noop_prob) * base_stay
    stderr = np.sqrt(expected * (1 - expected) / actions.size) + 1e-9
    assert abs((actions == C.STAY).mean() - expected) < 4 * stderr + 1e-12


def test_tiny_ppo_bc_run_keeps_its_frozen_bc_partner_unchanged(local_ray, tmp_path: Path) -> None:
    from ray.rllib.core.rl_module.rl_module import RLModule

    from bnash.policies.registry import shipped_path

    bc_file, sp_file = shipped_path("bc", "cramped_room"), shipped_path("ppo_sp", "cramped_room")
    export = tmp_path / "ppo_bc.pt"
    # The stock runner's partner is an RLModule in the checkpoint; the batched runner's is the policy
    # file itself, played inside its GameBatch, and never reaches the learner.
    main(["train", "ppo_bc", *TINY, "train.runner=rllib", f"partner.policy={bc_file}", f"init_from={sp_file}",
          f"export_path={export}", f"tracking.root={tmp_path / 'mlruns'}", f"run_dir={tmp_path / 'run'}",
          f"hydra.run.dir={tmp_path / 'h'}"])
    modules = tmp_path / "run" / "checkpoint" / "learner_group" / "learner" / "rl_module"
    partner = RLModule.from_checkpoint(str(modules / "partner"))
    bc = load_policy(bc_file).net.state_dict()
    after = partner.base.state_dict()
    assert bc.keys() == after.keys() and all(torch.equal(bc[k], after[k]) for k in bc)  # the partner never trained
    trained, start = load_policy(export).net.state_dict(), load_policy(sp_file).net.state_dict()
    assert any(not torch.equal(trained[k], start[k]) for k in start)  # the learner did, from PPO_SP's weights
    assert load_policy(export).kind == "ppo_bc"


def test_ppo_bc_with_a_2019_features_partner_and_the_share_schedule(local_ray, tmp_path: Path) -> None:
    from bnash.policies.registry import shipped_path

    torch.manual_seed(0)
    bc_file = save_policy(tmp_path / "bc.pt", PolicyNet(NetSpec("featurize_2019", (96,))),
                          EncodingSpec("featurize_2019", "cramped_room"), name="bc", kind="bc")
    root, export = tmp_path / "mlruns", tmp_path / "ppo_bc.pt"
    schedule = "partner.share_schedule=[[0,0.25],[800,0.75]]"
    main(["train", "ppo_bc", *TINY, "train.total_env_steps=800", f"partner.policy={bc_file}",
          f"init_from={shipped_path('ppo_sp', 'cramped_room')}", f"export_path={export}", schedule,
          f"tracking.root={root}", f"run_dir={tmp_path / 'run'}", f"hydra.run.dir={tmp_path / 'h'}"])
    (run,) = _runs(root)
    import mlflow

    client = mlflow.MlflowClient(tracking.tracking_uri(root))
    shares = [m.value for m in client.get_metric_history(run.info.run_id, "train/partner_share")]
    assert shares == [0.25, 0.5]  # the schedule at 0 and at 400 env steps, one value per iteration
    assert load_policy(export).encoding.observation == "features"  # the learner keeps its own encoding


def test_a_partner_or_start_on_another_encoding_is_refused(tmp_path: Path) -> None:
    torch.manual_seed(0)
    other = save_policy(tmp_path / "f19.pt", PolicyNet(NetSpec("featurize_2019", (96,))),
                        EncodingSpec("featurize_2019", "cramped_room"), name="x", kind="ppo_sp")
    with pytest.raises(SystemExit, match="was trained on 'featurize_2019' observations, but this run gives it 'features'"):
        main(["train", "sp", *TINY, f"init_from={other}", f"run_dir={tmp_path / 'run'}",
              f"tracking.root={tmp_path / 'mlruns'}", f"hydra.run.dir={tmp_path / 'h'}"])
