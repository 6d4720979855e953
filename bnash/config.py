"""Typed config schemas for the Hydra apps, registered in Hydra's ConfigStore.

Each YAML file under ``conf/`` starts from one of these schemas (``defaults: [<schema>, _self_]``),
so Hydra checks types and keys. Entry points turn the composed config into these dataclasses with
``OmegaConf.to_object`` and hand them to library code, which never sees a ``DictConfig``. Nested
configs are dataclasses too (an experiment's conditions hold :class:`ConditionConfig`, whose agents
are :class:`PlayerConfig`), so the conversion types them all; string kinds are enums, so Hydra
refuses a bad one while composing, naming the value and the ones allowed. The few fields that hold
an enum's names as strings (BC's ``observation``, ``history`` and ``which``; data replay's
``splits``) are checked against it in ``__post_init__``.

The training and data schemas check their own ranges in ``__post_init__``, which
``OmegaConf.to_object`` runs (``bnash`` prints a refusal in one line) and so does a Python caller
that builds one; :class:`PPOSettings` checks them in ``check()``, which the PPO trainer calls per
pipeline stage. What needs a file, a model or a server is checked by the command.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Final, TypeVar

from hydra.core.config_store import ConfigStore

from bnash.bayes_nash.agent import Ablation, BayesNashSettings, HumanRule, Planning
from bnash.bayes_nash.planner import Equilibrium, LeafValue, TypeSelection
from bnash.data.trials import ALL_SPLITS, SPLITS, Split
from bnash.env.layouts import STUDY_LAYOUTS
from bnash.env.observations import Observation, check_kind
from bnash.policies.artifact import HUMAN_MODEL_KINDS, check_history

E = TypeVar("E", bound=StrEnum)


def enum_member(kind: type[E], value: str, key: str) -> E:
    """``value`` as a member of ``kind``, else ValueError naming ``key`` and the members. OmegaConf hands
    a schema its members already; a Python caller may give the string."""
    try:
        return kind(value)
    except ValueError:
        raise ValueError(f"{key} must be one of {[m.value for m in kind]}, got {value!r}") from None


def check_positive_number(value: float, key: str) -> None:
    """A learning rate, a clip, a CPU share: a finite number > 0 (a negative learning rate would train)."""
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"{key} must be a positive number, got {value}")


def check_widths(widths: list[int], key: str, what: str = "layer widths") -> None:
    """A network's layer widths or filter counts: at least one, each >= 1."""
    if not widths or min(widths) < 1:
        raise ValueError(f"{key} must list positive {what}, got {list(widths)}")


@dataclass
class DataFetchConfig:
    """``bnash data fetch``: obtain the 2019 human-human trials and build the cache."""

    data_dir: str = "data"  # folder of the human-data cache (BNASH_DATA_DIR overrides in conf/)
    source_path: str | None = None  # a local overcooked_ai-1.1.0.tar.gz or folder of the pickles; None downloads
    layouts: list[str] = field(default_factory=lambda: list(STUDY_LAYOUTS))  # layouts to convert (merged into the cache)
    trust_source: bool = False  # unpickle a source whose sha256 is not the pinned one (it can run any code)


@dataclass
class DataReplayConfig:
    """``bnash data replay``: replay every logged transition through the simulator."""

    data_dir: str = "data"  # folder of the human-data cache
    layouts: list[str] = field(default_factory=lambda: list(STUDY_LAYOUTS))  # layouts to replay
    # Names of Split, as strings checked below: a bad name and an empty list get the same one line,
    # "splits must list some of train, test, play, got [...]".
    splits: list[str] = field(default_factory=lambda: list(SPLITS))  # splits to replay

    def __post_init__(self) -> None:
        if not self.splits or any(s not in ALL_SPLITS for s in self.splits):
            raise ValueError(f"splits must list some of {', '.join(ALL_SPLITS)}, got {list(self.splits)}")


@dataclass
class EnvConfig:
    """The game every trainer and evaluator plays."""

    layout: str = "cramped_room"  # a layout name (2019 aliases accepted) or a .layout path
    horizon_steps: int = 400  # steps per episode, as in the 2019 study
    observation: Observation = Observation.features  # features (compact, MLP), grid (lossless planes, CNN), featurize_2019 (MLP)
    shuffle_positions: bool = True  # swap the two seats with probability 0.5 per episode

    def __post_init__(self) -> None:
        # The layout is checked by its users (load_layout lists the known ones).
        if self.horizon_steps < 1:
            raise ValueError(f"env.horizon_steps must be a positive number of steps, got {self.horizon_steps}")
        self.observation = check_kind(self.observation, "env.observation")  # a Python caller may give the string


@dataclass
class ModelConfig:
    """The actor-critic network (bnash.policies.nets.NetSpec)."""

    hidden: list[int] = field(default_factory=lambda: [64, 64])  # dense layer widths
    conv_filters: list[int] = field(default_factory=lambda: [25, 25, 25])  # grid only: 5x5, 3x3, 3x3
    vf_share_layers: bool = False  # the value head shares the policy trunk

    def __post_init__(self) -> None:
        check_widths(self.hidden, "model.hidden")  # conv_filters: PPOTrainConfig's, where the observation is known


class Runner(StrEnum):
    """How PPO samples (docs/design/training_throughput.md)."""

    batched = "batched"  # bnash's BatchedGamesRunner: all of a runner's games in one numba call
    rllib = "rllib"  # RLlib's stock MultiAgentEnvRunner, one OvercookedMultiAgentEnv per game


@dataclass
class PPOSettings:
    """PPO hyperparameters and the sampling layout on Ray (REFERENCE §4 is the starting point)."""

    total_env_steps: int = 3_000_000  # training budget in env steps
    train_batch_size: int = 12_000  # env steps per iteration (per learner)
    minibatch_size: int = 2_000  # SGD minibatch
    num_epochs: int = 8  # SGD passes over each batch
    lr: float = 1e-3  # Adam learning rate
    gamma: float = 0.99  # discount
    gae_lambda: float = 0.95  # GAE lambda
    clip_param: float = 0.2  # PPO ratio clip
    grad_clip: float = 0.5  # global gradient-norm clip
    vf_loss_coeff: float = 0.5  # value loss weight
    vf_clip_param: float = 1000.0  # value clip, in return units (returns reach a few hundred)
    kl_coeff: float = 0.0  # no KL penalty: the clip does the work
    entropy_coeff_start: float = 0.1  # entropy bonus at step 0 ...
    entropy_coeff_end: float = 0.01  # ... falling linearly to this
    entropy_anneal_env_steps: int = 1_500_000  # ... over this many env steps
    shaping_anneal_env_steps: int = 1_500_000  # shaped-reward factor falls from 1 to 0 over these steps
    runner: Runner = Runner.batched  # batched: all of a runner's games in one call; rllib: RLlib's stock runner
    num_env_runners: int = 2  # sampling actors (0: sample in the training process)
    num_envs_per_env_runner: int = 8  # games per actor, stepped together
    num_cpus_per_env_runner: float = 1.0  # Ray CPUs reserved per actor

    def __post_init__(self) -> None:
        self.runner = enum_member(Runner, self.runner, "train.runner")

    def check(self) -> None:
        """The ranges, which RLlib would otherwise take (a negative lr trains) or reject from deep inside.

        Called by ``bnash.train.ppo.check_config`` rather than from ``__post_init__``: the pipeline
        checks each stage's settings that way and names the stage of a bad one.
        """
        for name in ("lr", "clip_param", "grad_clip", "vf_clip_param", "num_cpus_per_env_runner"):
            check_positive_number(getattr(self, name), f"train.{name}")
        ranges = [
            ("gamma", self.gamma, 0 < self.gamma <= 1, "in (0, 1]"),
            ("gae_lambda", self.gae_lambda, 0 <= self.gae_lambda <= 1, "in [0, 1]"),
            *((name, getattr(self, name), getattr(self, name) >= 0, "a number >= 0")
              for name in ("vf_loss_coeff", "kl_coeff", "entropy_coeff_start", "entropy_coeff_end",
                           "entropy_anneal_env_steps", "shaping_anneal_env_steps")),
        ]
        for name, value, ok, allowed in ranges:
            if not ok or not math.isfinite(value):
                raise ValueError(f"train.{name} must be {allowed}, got {value}")
        for name in ("total_env_steps", "train_batch_size", "minibatch_size", "num_epochs", "num_envs_per_env_runner"):
            if getattr(self, name) <= 0:
                raise ValueError(f"train.{name} must be positive, got {getattr(self, name)}")
        if self.num_env_runners < 0:
            raise ValueError(f"train.num_env_runners must be >= 0, got {self.num_env_runners}")
        if self.minibatch_size > self.train_batch_size:
            raise ValueError(f"train.minibatch_size ({self.minibatch_size}) must not exceed"
                             f" train.train_batch_size ({self.train_batch_size})")


class PartnerKind(StrEnum):
    """Who a PPO learner trains with."""

    self_play = "self_play"  # itself: both seats share one module
    fixed = "fixed"  # a frozen policy file (partner.policy), mixed with STAY at rate noop_prob
    population = "population"  # frozen policy files (partner.population); each game draws one per episode


@dataclass
class PartnerConfig:
    """Who the learner plays with: itself, a frozen policy mixed with STAY at rate noop_prob, or a
    frozen population of which each game draws one member per episode (weights: how often)."""

    kind: PartnerKind = PartnerKind.self_play  # self_play, fixed or population
    policy: str | None = None  # policy file of the fixed partner (None with noop_prob 1: always STAY)
    noop_prob: float = 0.0  # probability the partner takes STAY instead of its own action
    population: list[str] = field(default_factory=list)  # kind=population: the members' policy files
    weights: list[float] = field(default_factory=list)  # kind=population: draw weights, one per member; empty: equal
    # Carroll et al.'s PPO_BC schedule: [[env_steps, share], ...], piecewise linear, the share of
    # episodes played with the partner (the rest are self-play); empty: the partner in every episode.
    share_schedule: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.kind = enum_member(PartnerKind, self.kind, "partner.kind")


class BiasEvent(StrEnum):
    """Events a biased partner is rewarded for (bnash.env.events.EVENTS holds their definitions)."""

    onion_pickup = "onion_pickup"  # empty hands -> an onion
    dish_pickup = "dish_pickup"  # empty hands -> a dish
    potting = "potting"  # an onion into a pot
    soup_pickup = "soup_pickup"  # a dish -> a soup, at a pot
    serving = "serving"  # a soup delivered


@dataclass
class BiasConfig:
    """A bias of hidden-utility self-play: each seat adds ``reward`` x its own count of each event to
    its reward. Empty ``reward``: no bias. conf/bias/ holds the named ones."""

    name: str = ""  # the bias's name (conf/bias/<name>.yaml), in the exported policy's metadata
    reward: dict[str, float] = field(default_factory=dict)  # event -> reward per event (negative: a penalty)
    pot: int | None = None  # count the pot events (potting, soup_pickup) only at this pot; None: any pot

    def __post_init__(self) -> None:
        unknown = sorted(set(self.reward) - {e.value for e in BiasEvent})
        if unknown:
            raise ValueError(f"bias {self.name!r} rewards unknown event(s) {unknown}; events are"
                             f" {', '.join(e.value for e in BiasEvent)}")
        if self.pot is not None and self.pot < 0:
            raise ValueError(f"bias {self.name!r}: pot must be a pot index >= 0 or null, got {self.pot}")

    @property
    def active(self) -> bool:
        return any(v != 0.0 for v in self.reward.values())


@dataclass
class TrackingConfig:
    """MLflow: a SQLite database and artifacts under root."""

    root: str = "mlruns"  # tracking folder (mlflow.db and artifacts/)
    experiment: str = "bnash-train"  # MLflow experiment name


class Permission(StrEnum):
    """What a signed-in user of the tracking server may do with others' experiments (MLflow's basic auth)."""

    READ = "READ"
    EDIT = "EDIT"
    MANAGE = "MANAGE"
    NO_PERMISSIONS = "NO_PERMISSIONS"


@dataclass
class TrackingServeConfig:
    """``bnash tracking serve``: MLflow's basic-auth server on PostgreSQL, artifacts proxied.

    The admin account is MLFLOW_TRACKING_USERNAME / MLFLOW_TRACKING_PASSWORD from the environment;
    a lab's own database is BNASH_TRACKING_DB_URI (environment too: its URI may hold a password).
    """

    host: str = "127.0.0.1"  # where the server listens; another address serves the network (always behind basic auth)
    port: int = 5000  # its TCP port
    state_dir: str = "tracking_server"  # bnash's PostgreSQL (postgres/), the artifacts, the auth config and the log
    workers: int = 2  # the server's worker processes (2 cores here)
    default_permission: Permission = Permission.READ  # signed-in users' right on others' experiments
    pg_user: str = "postgres"  # the system user bnash's PostgreSQL runs as when started by root (it refuses root)
    postgres_bin: str | None = None  # the folder of initdb and pg_ctl; None: Debian's /usr/lib/postgresql/<v>/bin

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ValueError(f"port {self.port} is not a TCP port: give 1-65535")
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        if not self.host.strip():
            raise ValueError("host is empty: give an address to listen on, e.g. 127.0.0.1")


@dataclass
class RayConfig:
    """Where Ray runs: a local instance with num_cpus, or an existing cluster at address."""

    address: str | None = None  # e.g. "auto" or "10.0.0.1:6379"; None starts a local Ray
    num_cpus: int | None = 2  # CPUs of the local Ray (ignored with an address)
    temp_dir: str | None = None  # Ray's session folder; None: Ray's default


def check_snapshot_points(points: list[int], key: str) -> None:
    """Env steps at which to keep a learner: each >= 0, none twice."""
    if any(p < 0 for p in points):
        raise ValueError(f"{key} must list env steps >= 0, got {list(points)}")
    if len(set(points)) != len(points):
        raise ValueError(f"{key} repeats a point: {list(points)}")


@dataclass
class PPOTrainConfig:
    """``bnash train sp``: one PPO learner (self-play or with a fixed partner)."""

    name: str = "ppo_sp"  # run name, also the MLflow run name
    kind: str = "ppo_sp"  # what the exported policy is (ppo_sp, ppo_noop, ppo_bc)
    seed: int = 0  # seeds Ray/RLlib, torch, numpy and the evaluation
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: PPOSettings = field(default_factory=PPOSettings)
    partner: PartnerConfig = field(default_factory=PartnerConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    ray: RayConfig = field(default_factory=RayConfig)
    run_dir: str = "runs/ppo_sp/seed0"  # checkpoints, progress, learning curve
    export_path: str | None = None  # copy the final policy file here (e.g. the shipped models)
    init_from: str | None = None  # start the learner from this policy file's weights
    resume: bool = False  # continue from run_dir's last checkpoint
    overwrite: bool = False  # replace run_dir's checkpoint and an existing export_path
    checkpoint_every_iterations: int = 5  # save a checkpoint this often
    eval_episodes: int = 20  # 400-step episodes with the training partner after training
    torch_threads: int = 1  # torch threads per process (2 cores are shared by everything)
    bias: BiasConfig = field(default_factory=BiasConfig)  # extra reward on chosen events (self-play: both seats)
    snapshot_at: list[int] = field(default_factory=list)  # env steps at which to keep the learner as a policy file
    snapshot_dir: str | None = None  # where snapshots go, as <name>_at<steps>_s<seed>.pt; None: run_dir/snapshots

    def __post_init__(self) -> None:
        check_snapshot_points(self.snapshot_at, "snapshot_at")
        for name in ("checkpoint_every_iterations", "eval_episodes", "torch_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.env.observation == Observation.grid:
            check_widths(self.model.conv_filters, "model.conv_filters", "filter counts")


@dataclass
class PopulationConfig(PPOTrainConfig):
    """``bnash train noop``: PPO_noop^p for every p, trained in parallel on Ray.

    The inherited fields are shared by every member; member p gets its own name, partner
    (PPO_SP with noop rate p), run folder and export file.
    """

    noop_probs: list[float] = field(default_factory=lambda: [0.0, 0.25, 0.5, 0.75, 1.0])  # one learner per p
    partner_policy: str = "bnash/models/cramped_room/ppo_sp_s0.pt"  # PPO_SP, the partner's base policy
    init_from_partner: bool = True  # start each learner from PPO_SP's weights
    cpus_per_member: float = 0.4  # Ray CPUs per member: 5 x 0.4 share 2 cores; 1+ on a cluster
    export_dir: str | None = None  # copy each member's policy here as ppo_noop<p>_s<seed>.pt


@dataclass
class TrainPartnersConfig:
    """``bnash train partners``: PPO_SP, then the PPO_noop^p population with it as partner."""

    seed: int = 0  # seed of both stages
    models_dir: str = "bnash/models/cramped_room"  # where both stages export their policies
    overwrite: bool = False  # replace existing policies and checkpoints of both stages
    sp: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    noop: PopulationConfig = field(default_factory=PopulationConfig)


#: Observation kinds a human model can be cloned on (vectors for the 2019 MLP).
HUMAN_MODEL_OBSERVATIONS: Final = (Observation.featurize_2019, Observation.featurize_2019_counters, Observation.features)


@dataclass
class BCTrainConfig:
    """``bnash train bc``: behaviour cloning of the human trials (BC on train, H_proxy on test).

    ``observation``, ``history`` and ``which`` hold names of Observation (the vector kinds only),
    History and HumanModel as strings, checked in ``__post_init__``: a bad one is refused in
    bnash's words, ``<key> must be one of [...], got <value>``, as this command always has.
    """

    layout: str = "cramped_room"  # a layout with human data (2019 aliases accepted)
    data_dir: str = "data"  # folder of the human-data cache (BNASH_DATA_DIR overrides in conf/)
    seed: int = 0  # seeds the validation split, the initial weights and the minibatch order
    max_epochs: int = 100  # passes over the training rows, at most (2019: up to 100)
    patience: int = 10  # stop after this many epochs without a lower validation loss
    batch_size: int = 64  # rows per Adam step
    lr: float = 1e-3  # Adam learning rate
    hidden: list[int] = field(default_factory=lambda: [64, 64])  # MLP widths (2019: 64-64)
    observation: str = "featurize_2019"  # featurize_2019 (the 2019 models'), featurize_2019_counters, features (compact)
    history: str = "none"  # none, or prev_action: also the player's own previous action (beyond 2019)
    val_fraction: float = 0.15  # share of the games held out for validation (at least one game)
    unstuck: bool = True  # the exported models play with the 2019 unstuck rule by default
    horizon_steps: int = 400  # episode length of the encoding's time-left feature
    export_dir: str | None = None  # copy the policies here as <model>_s<seed>.pt (e.g. bnash/models/cramped_room)
    run_dir: str = "runs/bc/cramped_room/seed0"  # per-model policy, curves, confusion matrix, history
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    which: list[str] = field(default_factory=lambda: ["bc", "h_proxy"])  # bc: train split; h_proxy: test split
    torch_threads: int = 1  # torch threads (2 cores are shared by everything)
    overwrite: bool = False  # replace existing files in export_dir
    splits: list[Split] | None = None  # BC's splits, mixed, e.g. [train, play]; None: train (H_proxy: always test)
    init_from: str | None = None  # fine-tune BC from this policy file's weights (its encoding must match)

    def __post_init__(self) -> None:
        # The layout, the data and init_from are checked by bnash.train.bc.check_config.
        for key in ("max_epochs", "patience", "batch_size", "horizon_steps", "torch_threads"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be a positive integer, got {getattr(self, key)}")
        check_positive_number(self.lr, "lr")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        check_widths(self.hidden, "hidden")
        if check_kind(self.observation) not in HUMAN_MODEL_OBSERVATIONS:
            raise ValueError(f"observation must be one of {[o.value for o in HUMAN_MODEL_OBSERVATIONS]},"
                             f" got {self.observation!r}")
        check_history(self.history)
        unknown = [w for w in self.which if w not in HUMAN_MODEL_KINDS]
        if not self.which or unknown or len(set(self.which)) != len(self.which):
            raise ValueError(f"which must list distinct models among {list(HUMAN_MODEL_KINDS)}, got {list(self.which)}")
        if self.splits is not None:
            bad = [s for s in self.splits if s not in ALL_SPLITS or s == Split.test]
            if not self.splits or bad or len(set(self.splits)) != len(self.splits):
                raise ValueError(f"splits must list distinct splits among {[s for s in ALL_SPLITS if s != Split.test]},"
                                 f" got {[str(s) for s in self.splits]} (the test split's people are H_proxy's:"
                                 " evaluation only)")
            self.splits = [Split(s) for s in self.splits]  # a Python caller may give the strings


class PlayerKind(StrEnum):
    """What a player config builds (a user's class is ``_target_`` instead)."""

    policy = "policy"  # a policy spec of bnash.policies.registry
    bayes_nash = "bayes_nash"  # the Bayes-Nash agent over a type set


@dataclass
class PlayerConfig:
    """One side of a pairing: a policy spec, the Bayes-Nash agent, or a user's class.

    ``policy`` takes the forms of ``bnash.policies.registry`` (shipped names such as ppo_sp,
    ppo_noop0.75, bc, h_proxy, ppo_bc; random; stay; noop(<spec>,<p>); a .pt file; an import path).
    ``_target_`` names a user's Policy class, built with ``params`` (and ``layout=`` if it takes it).
    :func:`bnash.players.build_player` builds every form.
    """

    name: str = ""  # label in results; default: the policy spec, "bayes_nash", or the user's class with its params
    kind: PlayerKind = PlayerKind.policy  # policy or bayes_nash
    policy: str = "ppo_sp"  # the policy spec (kind=policy)
    types: list[Any] = field(default_factory=lambda: ["ppo_sp", "ppo_noop0.75"])  # Bayes-Nash type set
    bayes_nash: BayesNashSettings = field(default_factory=BayesNashSettings)  # k, H, ρ, ε, ...
    _target_: str | None = None  # a user's Policy class by import path: the plug-in point
    params: Any = None  # keyword arguments for _target_, e.g. partner.params={bias:0.5} (a node that takes any keys)


@dataclass
class EvaluateConfig:
    """``bnash evaluate``: one agent with one partner, N episodes per seed in both positions."""

    env: EnvConfig = field(default_factory=EnvConfig)
    agent: PlayerConfig = field(default_factory=lambda: PlayerConfig(kind=PlayerKind.bayes_nash))
    partner: PlayerConfig = field(default_factory=lambda: PlayerConfig(policy="h_proxy"))
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])  # episode seeds (and model seeds where shipped)
    models_root: str | None = None  # where shipped names resolve (<root>/<layout>/<name>_s<seed>.pt); None: bnash/models
    episodes_per_seed: int = 10  # episodes per seed, split evenly over the two positions
    fallback_model_seed: int | None = None  # play this model seed where episode seed s has no models; None: refuse
    parallel: bool = True  # run the (seed, position) units as Ray tasks when Ray has more than one CPU
    gif: bool = True  # log a GIF of one episode
    output_dir: str = "outputs/evaluate"  # local copies of the artifacts
    tracking: TrackingConfig = field(default_factory=lambda: TrackingConfig(experiment="bnash-eval"))
    ray: RayConfig = field(default_factory=RayConfig)
    skip_finished: bool = False  # in a sweep: skip a job whose MLflow run already FINISHED
    sweep_name: str | None = None  # groups sweep jobs under one MLflow parent run


@dataclass
class ConditionConfig:
    """One condition of an experiment: its agents, each paired with every experiment's partner."""

    agents: list[PlayerConfig] = field(default_factory=list)


@dataclass
class BayesNashOverrides:
    """Settings for every Bayes-Nash agent of an experiment (``bayes_nash.k=8``): the fields of
    ``BayesNashSettings``, each null to keep every agent's own."""

    k: int | None = None
    plan_steps: int | None = None
    stay_prob: float | None = None
    floor: float | None = None
    prior: list[float] | None = None
    replan_every: int | None = None
    equilibrium: Equilibrium | None = None
    leaf_value: LeafValue | None = None
    leaf_discount: float | None = None
    leaf_scale: float | None = None
    type_selection: TypeSelection | None = None
    ablation: Ablation | None = None
    true_type: str | None = None
    planning: Planning | None = None
    human_rule: HumanRule | None = None

    def given(self) -> dict[str, Any]:
        """The settings set, by name."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def apply(self, settings: BayesNashSettings) -> BayesNashSettings:
        """``settings`` with the ones set here in their place."""
        return dataclasses.replace(settings, **self.given())


@dataclass
class ExperimentConfig:
    """``bnash experiment``: the paper's experiments, each a partner, over conditions of agents."""

    name: str = "paper"  # MLflow parent-run prefix
    env: EnvConfig = field(default_factory=EnvConfig)
    partners: dict[str, PlayerConfig] = field(default_factory=dict)  # experiment name -> partner
    conditions: dict[str, ConditionConfig] = field(default_factory=dict)  # condition -> its agents
    bayes_nash: BayesNashOverrides = field(default_factory=BayesNashOverrides)  # for every Bayes-Nash agent, e.g. {k: 8}
    models_root: str | None = None  # where shipped names resolve (<root>/<layout>/<name>_s<seed>.pt); None: bnash/models
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])  # episode seed s plays training seed s's models
    episodes_per_seed: int = 10  # split evenly over the two positions
    fallback_model_seed: int | None = None  # play this model seed where seed s has no models; None: refuse
    parallel: bool = True
    gif: bool = True
    output_dir: str = "outputs/experiment"  # the figure, the table, results.json
    tracking: TrackingConfig = field(default_factory=lambda: TrackingConfig(experiment="bnash-experiments"))
    ray: RayConfig = field(default_factory=RayConfig)


@dataclass
class CrossplayConfig:
    """``bnash crossplay``: every agent with every partner, in both seats over seeds.

    The rows are ``agents``; the columns are the same agents, then ``extra_partners``. Each cell is
    one pairing (one Ray task with ``parallel``); a cell whose models are missing is left blank.
    """

    name: str = "crossplay"  # MLflow run-name prefix
    env: EnvConfig = field(default_factory=EnvConfig)
    agents: list[PlayerConfig] = field(default_factory=list)  # the rows, and the first columns
    extra_partners: list[PlayerConfig] = field(default_factory=list)  # more columns only (random, stay)
    models_root: str | None = None  # where shipped names resolve (<root>/<layout>/<name>_s<seed>.pt); None: bnash/models
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])  # episode seed s plays training seed s's models
    episodes_per_seed: int = 4  # per cell and seed, split evenly over the two seats
    fallback_model_seed: int | None = None  # play this model seed where seed s has no models; None: the cell is blank
    parallel: bool = True  # one Ray task per cell when Ray has more than one CPU
    cpus_per_cell: float = 1.0  # Ray CPUs reserved by each cell's task
    output_dir: str | None = None  # the heatmap and the tables; None: outputs/crossplay/<layout>
    overwrite: bool = False  # replace the files of an earlier crossplay in output_dir
    tracking: TrackingConfig = field(default_factory=lambda: TrackingConfig(experiment="bnash-crossplay"))
    ray: RayConfig = field(default_factory=RayConfig)


@dataclass
class ClusterConfig:
    """Population members that one best response is trained with (each drawn with equal weight)."""

    name: str = ""  # the best response is br_<name>_s<seed>.pt
    members: list[str] = field(default_factory=list)  # model names of the seed, e.g. [ppo_sp_at0, ppo_bias_server]


@dataclass
class PartnerPopulationConfig:
    """The pipeline's human-data-free partner populations and the robots trained with them (issue 22).

    Per seed s, into ``<models_root>/<layout>``:

    - ``snapshots``: PPO_SP re-run with seed s up to the last of ``snapshot_at``, keeping the learner
      at each point (FCP's skill levels; the final level is ``ppo_sp_s<s>`` itself)
      -> ``ppo_sp_at<steps>_s<s>.pt``;
    - ``fcp``: PPO with the population of every ``fcp_seeds`` PPO_SP at every level
      -> ``fcp_s<s>.pt``;
    - ``biased``: self-play from PPO_SP with each bias of ``biases`` -> ``ppo_bias_<name>_s<s>.pt``;
    - ``br``: one best response per cluster of ``br_clusters`` (members of seed s)
      -> ``br_<cluster>_s<s>.pt``: with the members as its human model, a type of the paper's form.
    """

    enabled: bool = False  # true: the pipeline runs these stages after PPO_BC
    snapshot_at: list[int] = field(default_factory=lambda: [0, 600_000])  # env steps of the kept levels
    snapshots: PPOTrainConfig = field(default_factory=PPOTrainConfig)  # the re-run's settings (sp's)
    fcp_seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])  # whose PPO_SP levels FCP plays with
    fcp_with_biased: bool = False  # FCP's population also holds the seed's own biased partners
    fcp: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    bias_defs: dict[str, BiasConfig] = field(default_factory=dict)  # every defined bias, by name (conf/bias/)
    biases: list[str] = field(default_factory=list)  # the biased partners to train, by name
    biased: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    br_clusters: list[ClusterConfig] = field(default_factory=list)  # one best response per cluster of seed s's models
    br: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    cpus_per_member: float = 1.0  # Ray CPUs per biased or best-response learner trained in parallel

    def __post_init__(self) -> None:
        check_snapshot_points(self.snapshot_at, "population.snapshot_at")
        if not self.snapshot_at:
            raise ValueError("population.snapshot_at is empty: give the env steps of the skill levels, e.g. [0, 600000]")
        if self.cpus_per_member <= 0:
            raise ValueError(f"population.cpus_per_member must be positive, got {self.cpus_per_member}")


@dataclass
class PipelineConfig:
    """``bnash pipeline``: data, every training run, then both experiments, for one or more seeds.

    Every stage's layout is ``layout``; each seed's models go to ``<models_root>/<layout>`` as
    ``<name>_s<seed>.pt``, where the experiment finds them. A stage whose exports already exist is
    skipped unless ``overwrite``.
    """

    layout: str = "cramped_room"  # the kitchen of every stage
    seeds: list[int] = field(default_factory=lambda: [0])  # training seeds; the experiment uses the same seeds
    models_root: str = "bnash/models"  # <models_root>/<layout>/<name>_s<seed>.pt
    run_root: str = "runs/pipeline"  # checkpoints and curves of every training run
    overwrite: bool = False  # retrain stages whose models exist
    run_experiments: bool = True  # false: train only (to train seeds or layouts in pieces)
    data: DataFetchConfig = field(default_factory=DataFetchConfig)
    sp: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    noop: PopulationConfig = field(default_factory=PopulationConfig)
    bc: BCTrainConfig = field(default_factory=BCTrainConfig)
    ppo_bc: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    population: PartnerPopulationConfig = field(default_factory=lambda: PartnerPopulationConfig())
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    ray: RayConfig = field(default_factory=RayConfig)


def register_configs() -> None:
    """Register every schema under its name, for the ``defaults`` lists in ``conf/``."""
    cs = ConfigStore.instance()
    cs.store(name="data_fetch_schema", node=DataFetchConfig)
    cs.store(name="data_replay_schema", node=DataReplayConfig)
    cs.store(name="train_ppo_schema", node=PPOTrainConfig)
    cs.store(name="train_population_schema", node=PopulationConfig)
    cs.store(name="train_partners_schema", node=TrainPartnersConfig)
    cs.store(name="evaluate_schema", node=EvaluateConfig)
    cs.store(name="experiment_schema", node=ExperimentConfig)
    cs.store(name="pipeline_schema", node=PipelineConfig)
    cs.store(name="crossplay_schema", node=CrossplayConfig)
    cs.store(name="train_bc_schema", node=BCTrainConfig)
    cs.store(name="play_schema", node=PlayConfig)
    cs.store(name="tracking_serve_schema", node=TrackingServeConfig)
    cs.store(name="bias_schema", node=BiasConfig)
    from bnash.study.schema import register_study_configs  # the study's schemas live with the study

    register_study_configs(cs)


@dataclass
class PlayConfig:
    """``bnash play``: a local web game of a person with an agent, recorded into the play split."""

    layout: str = "cramped_room"  # a layout name (2019 aliases accepted) or a .layout path
    horizon_steps: int = 400  # steps per game, as in the 2019 study
    tick_ms: int = 150  # one step every tick_ms; a player who pressed nothing stays (the 2019 web game's rate)
    human_seat: int = 0  # the person's seat: 0 (blue) or 1 (green); the agent takes the other
    agent: PlayerConfig = field(default_factory=lambda: PlayerConfig(kind=PlayerKind.bayes_nash))  # any agent bnash knows
    models_root: str | None = None  # where shipped names resolve; None: bnash/models
    model_seed: int = 0  # training seed of the agent's models
    host: str = "127.0.0.1"  # this machine only; another address serves the network
    port: int = 8765  # 0: any free port (the URL is printed)
    data_dir: str = "data"  # the human-data cache the play split goes to (BNASH_DATA_DIR overrides in conf/)
    max_games: int = 8  # concurrent games, one per browser tab
    agent_processes: int = 2  # worker processes the agents plan in (2 cores), besides the server and its recorder
    tile_px: int = 64  # side of a grid cell in the page's frames
    seed: int | None = None  # seeds every game's agent randomness; None: fresh entropy
