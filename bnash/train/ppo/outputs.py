"""The steps after the loop: the exported policy, its evaluation with the training partner, and the
files a run leaves (the learning curve, the history, the policy's copy at ``export_path``)."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from bnash import plots, tracking
from bnash.config import PPOTrainConfig
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, sparse_returns_in_both_seats
from bnash.policies.artifact import EncodingSpec, TorchPolicy, load_policy, save_policy
from bnash.policies.base import NoopPartner, Policy, StayPolicy
from bnash.policies.nets import PolicyNet
from bnash.runtime import provenance
from bnash.train.ppo.errors import TrainingError
from bnash.train.ppo.rllib_config import learner_module

POLICY_FILE = "policy.pt"  # the trained learner in run_dir, as a Ray-free policy file


def partner_policy(cfg: PPOTrainConfig) -> Policy | None:
    """The training partner as a bnash policy (for evaluation), or None for self-play."""
    if cfg.partner.kind in ("self_play", "population"):
        return None
    if not 0.0 <= cfg.partner.noop_prob <= 1.0:
        raise TrainingError(f"partner.noop_prob must be in [0, 1], got {cfg.partner.noop_prob}")
    if cfg.partner.policy is None:
        if cfg.partner.noop_prob < 1.0:
            raise TrainingError("partner.policy is required unless partner.noop_prob is 1")
        return StayPolicy()
    base = load_policy(cfg.partner.policy)
    base.check_layout(load_layout(cfg.env.layout).name)
    return NoopPartner(base, cfg.partner.noop_prob) if cfg.partner.noop_prob > 0 else base


def snapshot_name(name: str, env_steps: int) -> str:
    """``<name>_at<steps>``, the steps in thousands where whole (``ppo_sp_at600k``, ``ppo_sp_at0``)."""
    steps = f"{env_steps // 1000}k" if env_steps and env_steps % 1000 == 0 else str(env_steps)
    return f"{name}_at{steps}"


def snapshot_path(cfg: PPOTrainConfig, env_steps: int) -> Path:
    """Where the snapshot of ``cfg``'s learner at ``env_steps`` goes."""
    folder = Path(cfg.snapshot_dir) if cfg.snapshot_dir else Path(cfg.run_dir) / "snapshots"
    return folder / f"{snapshot_name(cfg.name, env_steps)}_s{cfg.seed}.pt"


def partners_metadata(cfg: PPOTrainConfig) -> dict[str, Any]:
    """Who the learner trained with, as the exported policy's metadata says it: the partner's kind,
    the partner files by name (a population's with their draw weights), and the bias."""
    partner = cfg.partner
    files = [partner.policy] if partner.kind == "fixed" and partner.policy else list(partner.population)
    meta: dict[str, Any] = {"partner": str(partner.kind), "noop_prob": partner.noop_prob,
                            "partners": [Path(f).stem for f in files]}
    if partner.kind == "population":
        weights = list(partner.weights) or [1.0] * len(files)
        meta["partner_weights"] = [w / sum(weights) for w in weights]
    if cfg.bias.active:
        meta["bias"] = {"name": cfg.bias.name, "reward": dict(cfg.bias.reward), "pot": cfg.bias.pot}
    return meta


def export_policy(algo: Any, cfg: PPOTrainConfig, path: Path, env_steps: int, name: str,
                  extra: dict[str, Any] | None = None) -> TorchPolicy:
    """Write the learner's network as a Ray-free policy file and return it loaded back; ``extra`` is
    added to its metadata."""
    module = learner_module(algo, cfg)
    net = PolicyNet(module.net.spec)
    net.load_state_dict({k: v.detach().cpu() for k, v in module.net.state_dict().items()})
    encoding = EncodingSpec(cfg.env.observation, load_layout(cfg.env.layout).name, cfg.env.horizon_steps)
    metadata = {
        "layout": encoding.layout,
        "seed": cfg.seed,
        "stage": cfg.kind,
        "env_steps": int(env_steps),
        "git_commit": provenance.git_commit(),
        "runner": str(cfg.train.runner),
        **partners_metadata(cfg),
        "init_from": Path(cfg.init_from).stem if cfg.init_from else None,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **(extra or {}),
    }
    save_policy(path, net, encoding, name=name, kind=cfg.kind, metadata=metadata)
    return load_policy(path)


def evaluate_with_partner(cfg: PPOTrainConfig, policy: Policy) -> tuple[float, float, int]:
    """Mean ± standard error of the sparse return of ``policy`` with its training partner (itself in
    self-play, every member of a population) over ``eval_episodes`` episodes, half in each seat (it
    trained in both), seeded by ``cfg.seed``; and the number of episodes played."""
    layout, rng = load_layout(cfg.env.layout), np.random.default_rng(cfg.seed)
    if cfg.partner.kind == "population":
        returns = population_returns(cfg, policy, rng)
    else:
        returns = sparse_returns_in_both_seats(layout, policy, partner_policy(cfg) or policy, cfg.eval_episodes, rng)
    return (*mean_and_stderr(returns), len(returns))


def population_returns(cfg: PPOTrainConfig, policy: Policy, rng: np.random.Generator) -> np.ndarray:
    """Sparse returns of ``policy`` with every population member: ``eval_episodes`` in all, shared
    out in proportion to the draw weights (at least 2 per member, one in each seat)."""
    members = cfg.partner.population
    weights = np.asarray(list(cfg.partner.weights) or [1.0] * len(members), dtype=np.float64)
    counts = np.maximum(2, np.round(cfg.eval_episodes * weights / weights.sum())).astype(int)
    layout = load_layout(cfg.env.layout)
    returns = []
    for path, count, weight in zip(members, counts, weights, strict=True):
        if weight <= 0:
            continue
        member = load_policy(path)
        partner = NoopPartner(member, cfg.partner.noop_prob) if cfg.partner.noop_prob > 0 else member
        returns.append(sparse_returns_in_both_seats(layout, policy, partner, int(count), rng))
    return np.concatenate(returns)


def write_run_files(cfg: PPOTrainConfig, run_id: str, history: list[dict[str, float]]) -> None:
    """The policy file and the learning curve as MLflow artifacts; the history as ``history.json``."""
    run_dir = Path(cfg.run_dir)
    tracking.log_artifact(run_id, run_dir / POLICY_FILE, "policy")
    curve = plots.ppo_learning_curve_png(history, run_dir / "learning_curve.png", f"{cfg.name} on {cfg.env.layout}")
    tracking.log_artifact(run_id, curve, "plots")
    (run_dir / "history.json").write_text(json.dumps(history))


def copy_export(cfg: PPOTrainConfig, log: Any) -> str:
    """Copy the policy file to ``export_path`` if one is set; returns where the policy is."""
    policy = Path(cfg.run_dir) / POLICY_FILE
    if not cfg.export_path:
        return str(policy)
    Path(cfg.export_path).parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(policy, cfg.export_path)
    log(f"[{cfg.name}] exported {cfg.export_path}")
    return str(cfg.export_path)
