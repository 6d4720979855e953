"""The common policy interface: sampling, the noop partner's STAY rate, artifacts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations.compact_features import num_features
from bnash.env.state import start_state
from bnash.policies.artifact import EncodingSpec, PolicyArtifactError, load_policy, save_policy
from bnash.policies.base import MixturePolicy, NoopPartner, StayPolicy, UniformRandomPolicy, sample_actions
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.policies.registry import resolve_policy

LAYOUT = load_layout("cramped_room")


@pytest.fixture
def policy_file(tmp_path: Path) -> Path:
    torch.manual_seed(1)
    net = PolicyNet(NetSpec("features", (num_features(LAYOUT),), hidden=(16, 16)))
    return save_policy(tmp_path / "p.pt", net, EncodingSpec("features", "cramped_room"), name="p", kind="test",
                       metadata={"seed": 3})


def test_sample_actions_follows_the_distribution() -> None:
    probs = np.tile([0.1, 0.0, 0.2, 0.0, 0.6, 0.1], (20000, 1))
    counts = np.bincount(sample_actions(probs, np.random.default_rng(0)), minlength=6) / 20000
    assert np.allclose(counts, probs[0], atol=0.015) and counts[1] == 0 and counts[3] == 0


@pytest.mark.parametrize("noop_prob", [0.0, 0.5, 1.0])
def test_noop_partner_takes_stay_at_rate_p(noop_prob: float) -> None:
    partner = NoopPartner(UniformRandomPolicy(), noop_prob)
    state = start_state(LAYOUT, 20000)
    actions = partner.act(state, 0, np.random.default_rng(0))
    expected = noop_prob + (1 - noop_prob) / C.NUM_ACTIONS
    stderr = np.sqrt(expected * (1 - expected) / actions.size)
    assert abs((actions == C.STAY).mean() - expected) <= 4 * stderr + 1e-12
    assert np.allclose(partner.action_probs(state, 0)[0, C.STAY], expected)


def test_noop_rate_outside_0_1_raises() -> None:
    with pytest.raises(ValueError, match=r"noop_prob must be in \[0, 1\], got 1.2"):
        NoopPartner(StayPolicy(), 1.2)


def test_a_mixture_plays_each_member_equally_and_scores_by_their_mean() -> None:
    mixture = resolve_policy("mixture(stay, noop(random,0.5))", "cramped_room")
    assert isinstance(mixture, MixturePolicy) and mixture.history_free and len(mixture.members) == 2
    state = start_state(LAYOUT, 20000)
    stay_share = 0.5 + 0.5 * (0.5 + 0.5 / C.NUM_ACTIONS)  # half the steps STAY, half noop(random, 0.5)
    np.testing.assert_allclose(mixture.action_probs(state, 1)[0, C.STAY], stay_share)
    actions = mixture.act(state, 1, np.random.default_rng(0))
    assert abs((actions == C.STAY).mean() - stay_share) <= 4 * np.sqrt(stay_share * (1 - stay_share) / actions.size)
    shipped = resolve_policy("mixture(ppo_sp_at0,ppo_sp)", "cramped_room")
    members = [resolve_policy(m, "cramped_room") for m in ("ppo_sp_at0", "ppo_sp")]
    np.testing.assert_allclose(shipped.action_probs(state, 0)[:3],
                               np.mean([m.action_probs(state, 0)[:3] for m in members], axis=0))


def test_a_mixture_refuses_members_of_two_layouts_and_empty_entries(policy_file: Path) -> None:
    ring = PolicyNet(NetSpec("features", (num_features(load_layout("coordination_ring")),), hidden=(16, 16)))
    other = load_policy(save_policy(policy_file.parent / "ring.pt", ring, EncodingSpec("features", "coordination_ring"),
                                    name="ring", kind="test"))
    with pytest.raises(ValueError, match=r"different layouts: \['coordination_ring', 'cramped_room'\]"):
        MixturePolicy([load_policy(policy_file), other])
    with pytest.raises(ValueError, match="empty entry"):
        resolve_policy("mixture(ppo_sp,,stay)", "cramped_room")


def test_artifact_round_trip_gives_identical_outputs(policy_file: Path) -> None:
    policy = load_policy(policy_file)
    again = load_policy(policy_file)
    state = start_state(LAYOUT, 5)
    assert np.array_equal(policy.action_probs(state, 0), again.action_probs(state, 0))
    assert policy.metadata == {"seed": 3} and policy.layout_name == "cramped_room"
    with pytest.raises(ValueError, match="trained for layout 'cramped_room', not 'coordination_ring'"):
        policy.check_layout("coordination_ring")


def test_artifact_errors_name_the_file(tmp_path: Path, policy_file: Path) -> None:
    with pytest.raises(PolicyArtifactError, match="does not exist"):
        load_policy(tmp_path / "none.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(PolicyArtifactError, match=r"bad\.pt' is corrupt") as err:
        load_policy(bad)
    assert "weights_only" not in str(err.value)  # never the hint that leads to unpickling code
    import pickle

    class Payload:
        def __reduce__(self):  # a pickle that would run code if it were loaded unsafely
            return (print, ("ran",))

    crafted = tmp_path / "crafted.pt"
    torch.save({"format": "bnash-policy", "x": Payload()}, crafted, pickle_module=pickle)
    with pytest.raises(PolicyArtifactError) as err:
        load_policy(crafted)
    assert "weights_only" not in str(err.value) and "never unpickles code" in str(err.value)
    other = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(PolicyArtifactError, match="not a bnash policy file"):
        load_policy(other)
    payload = torch.load(policy_file, weights_only=True)
    payload["state_dict"].pop(next(iter(payload["state_dict"])))
    torch.save(payload, tmp_path / "broken.pt")
    with pytest.raises(PolicyArtifactError, match="incompatible"):
        load_policy(tmp_path / "broken.pt")


def test_artifact_loads_without_ray_quickly(policy_file: Path) -> None:
    import subprocess
    import sys

    code = (
        "import sys, time; t = time.time(); from bnash.policies.artifact import load_policy; "
        f"load_policy({str(policy_file)!r}); assert 'ray' not in sys.modules; print(time.time() - t)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert float(out.stdout.strip()) < 5.0  # import torch + numba + load; the load itself is milliseconds


@pytest.mark.parametrize(("observation", "shape", "shared"), [("features", None, False), ("features", None, True),
                                                              ("grid", (22, 4, 5), False)])
def test_inference_passes_give_the_module_passes_bit_for_bit(observation: str, shape: tuple | None, shared: bool) -> None:
    torch.manual_seed(0)
    obs_shape = shape or (num_features(load_layout("cramped_room")),)
    net = PolicyNet(NetSpec(observation, obs_shape, hidden=(64, 64), conv_filters=(4,), vf_share_layers=shared)).eval()
    torch.nn.init.normal_(net.pi_head.weight, std=1.0)  # logits far from zero
    for rows in (1, 4, 37, 400):
        obs = torch.rand((rows, *obs_shape))
        with torch.no_grad():
            logits, value = net.logits(obs), net.value(obs)
        assert torch.equal(net.infer_logits(obs), logits)
        assert torch.equal(net.infer_value(obs), value)
        assert logits.std() > 0.1


def test_a_model_in_another_layouts_folder_is_refused_naming_both(tmp_path: Path) -> None:
    import shutil

    from bnash.policies.registry import UnknownPolicyError, resolve_policy, shipped_path

    misplaced = tmp_path / "coordination_ring" / "ppo_sp_s0.pt"
    misplaced.parent.mkdir()
    shutil.copyfile(shipped_path("ppo_sp", "cramped_room"), misplaced)
    with pytest.raises(UnknownPolicyError) as err:
        resolve_policy("ppo_sp", "coordination_ring", 0, tmp_path)
    assert str(err.value) == (f"{misplaced} is in the folder of layout 'coordination_ring', but its metadata says it"
                              " was trained for layout 'cramped_room'")
    assert resolve_policy("ppo_sp", "cramped_room", 0).layout_name == "cramped_room"  # where it belongs, it loads
