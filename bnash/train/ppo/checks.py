"""Fail fast: every setting of a training run, checked before Ray starts, each bad one named with what
is allowed."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Collection
from pathlib import Path

from bnash import tracking
from bnash.config import PartnerKind, PPOTrainConfig, Runner
from bnash.env.layouts import load_layout
from bnash.env.observations import check_observation
from bnash.policies.artifact import PolicyArtifactError, load_policy
from bnash.runtime.ray_session import check_ray_config
from bnash.train.game_batch import check_weights
from bnash.train.ppo.checkpoint import check_fresh_start, check_resumable
from bnash.train.ppo.errors import TrainingError
from bnash.train.ppo.outputs import partner_policy, snapshot_path


def check_config(cfg: PPOTrainConfig, pending: Collection[str] = ()) -> None:
    """Fail fast, before Ray starts, on a bad value; the message names it and what is allowed.

    ``pending``: policy files that an earlier stage of the same command writes; a partner or a
    starting point among them is checked when that stage has run.
    """
    if pending:
        cfg = _without_pending(cfg, pending)
    load_layout(cfg.env.layout)  # raises LayoutError listing the known layouts
    try:
        cfg.train.check()  # the other schemas' ranges were checked when they were built (__post_init__)
        check_ray_config(cfg.ray)
        tracking.check_root(cfg.tracking.root)
    except ValueError as err:
        raise TrainingError(str(err)) from err
    _check_share_schedule(cfg)
    _check_population_partner(cfg)
    _check_bias_and_snapshots(cfg)
    try:
        partner = partner_policy(cfg)
        if partner is not None and not partner.history_free:
            raise TrainingError(f"partner.policy {cfg.partner.policy!r} depends on its own past actions"
                                " (history=prev_action); a frozen RLlib partner must be history-free")
        if cfg.init_from:
            check_observation(cfg.env.observation, load_policy(cfg.init_from).encoding.observation,
                              f"init_from {cfg.init_from!r}")
    except (PolicyArtifactError, ValueError) as err:
        raise TrainingError(str(err)) from err
    if cfg.resume:
        check_resumable(cfg)
    else:
        check_fresh_start(cfg)
    if cfg.export_path and Path(cfg.export_path).exists() and not cfg.overwrite:
        raise TrainingError(f"export_path {cfg.export_path} exists: overwrite=true replaces it, or give another export_path")
    if not cfg.resume and not cfg.overwrite:
        for point in cfg.snapshot_at:
            if snapshot_path(cfg, point).exists():
                raise TrainingError(f"snapshot {snapshot_path(cfg, point)} exists: overwrite=true replaces it,"
                                    " or give another snapshot_dir")


def _check_population_partner(cfg: PPOTrainConfig) -> None:
    """``partner.kind=population``: members and weights, each member a readable, history-free policy
    file of this layout; one line naming what is wrong."""
    partner = cfg.partner
    if partner.kind != "population":
        if partner.population or partner.weights:
            raise TrainingError(f"partner.population and partner.weights need partner.kind=population, not"
                                f" {str(partner.kind)!r}")
        return
    if cfg.train.runner != Runner.batched:
        raise TrainingError("partner.kind=population needs train.runner=batched: the population plays inside the"
                            " batched runner's GameBatch")
    if partner.policy is not None:
        raise TrainingError("partner.kind=population takes its members from partner.population, not partner.policy")
    if not partner.population:
        raise TrainingError("partner.population is empty: list the members' policy files")
    if not 0.0 <= partner.noop_prob <= 1.0:
        raise TrainingError(f"partner.noop_prob must be in [0, 1], got {partner.noop_prob}")
    try:
        check_weights(partner.weights, len(partner.population), "partner.weights")
    except ValueError as err:
        raise TrainingError(str(err)) from err
    layout = load_layout(cfg.env.layout).name
    for path in partner.population:
        try:
            member = load_policy(path)
        except PolicyArtifactError as err:
            raise TrainingError(f"partner.population member {path}: {err}") from err
        if member.layout_name != layout:
            raise TrainingError(f"partner.population member {path} was trained on layout {member.layout_name!r},"
                                f" this run is on {layout!r}")
        if not member.history_free:
            raise TrainingError(f"partner.population member {path} depends on its own past actions"
                                " (history=prev_action); a frozen partner must be history-free")


def _check_bias_and_snapshots(cfg: PPOTrainConfig) -> None:
    if cfg.bias.active and cfg.train.runner != Runner.batched:
        raise TrainingError(f"bias {cfg.bias.name!r} needs train.runner=batched: the bias reward is added in the"
                            " batched runner's GameBatch")
    pots = load_layout(cfg.env.layout).num_pots
    if cfg.bias.pot is not None and cfg.bias.pot >= pots:
        raise TrainingError(f"bias {cfg.bias.name!r} counts at pot {cfg.bias.pot}, but layout {cfg.env.layout!r}"
                            f" has {pots} pot(s): give a pot index below {pots}")
    late = [p for p in cfg.snapshot_at if p > cfg.train.total_env_steps]
    if late:
        raise TrainingError(f"snapshot_at {late} lies beyond train.total_env_steps ({cfg.train.total_env_steps}):"
                            " training never reaches it")


def _check_share_schedule(cfg: PPOTrainConfig) -> None:
    points = cfg.partner.share_schedule
    if points and cfg.partner.kind == "self_play":
        raise TrainingError("partner.share_schedule needs partner.kind=fixed: self-play has no partner to share with")
    for point in points:
        numbers = isinstance(point, list | tuple) and all(isinstance(v, int | float) for v in point)
        if not numbers or len(point) != 2 or point[0] < 0 or not 0.0 <= point[1] <= 1.0:
            raise TrainingError(
                f"partner.share_schedule must list [env_steps >= 0, share in [0, 1]] points, got {list(point)}"
            )


def _without_pending(cfg: PPOTrainConfig, pending: Collection[str]) -> PPOTrainConfig:
    """``cfg`` less its references to policy files that an earlier stage has yet to write."""
    later = {os.path.abspath(p) for p in pending}
    partner, init_from = cfg.partner, cfg.init_from
    if partner.policy is not None and os.path.abspath(partner.policy) in later:
        if not 0.0 <= partner.noop_prob <= 1.0:
            raise TrainingError(f"partner.noop_prob must be in [0, 1], got {partner.noop_prob}")
        partner = dataclasses.replace(partner, policy=None, noop_prob=1.0)
    if init_from is not None and os.path.abspath(init_from) in later:
        init_from = None
    if partner.population:
        # Weights are checked in full here; members written later are checked once they exist.
        try:
            check_weights(partner.weights, len(partner.population), "partner.weights")
        except ValueError as err:
            raise TrainingError(str(err)) from err
        kept = [i for i, p in enumerate(partner.population) if os.path.abspath(p) not in later]
        if kept:
            partner = dataclasses.replace(partner, population=[partner.population[i] for i in kept],
                                          weights=[partner.weights[i] for i in kept] if partner.weights else [])
        else:  # every member is written later: nothing to check yet
            partner = dataclasses.replace(partner, kind=PartnerKind.self_play, population=[], weights=[])
    return dataclasses.replace(cfg, partner=partner, init_from=init_from)

