"""The typed schema of a study, ``conf/study/<name>.yaml``, and of the ``bnash study`` commands' config.

A study is a within-subject design over agents. Every participant plays every condition (an agent
in any form ``bnash play`` takes: a :class:`~bnash.config.PlayerConfig`) for
``rounds_per_condition`` rounds, the conditions in an order counterbalanced by a balanced Latin
square (:mod:`bnash.study.design`), after a practice round with a fixed partner. After each round
of a condition they answer the post-round questions (Likert items and free text). The pages around
the games (consent, instructions, the end page with its completion code) are text files.

Every value is checked in ``__post_init__``, so when Hydra's config becomes these objects
(``OmegaConf.to_object``), before any server starts; a bad one raises ValueError in one line naming
the value and what is allowed. The agents, layouts, tick and horizon are checked by
:func:`bnash.play.command.check_play`, the check ``bnash play`` itself makes, on each (condition,
layout) pair: an unknown agent or layout stops a study as it stops ``bnash play``.

Text files are paths; a relative one is relative to :data:`STUDY_CONF_DIR` (``conf/study/``, where
the study configs live), so a study reads the same texts from any working directory.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, Final

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from bnash.config import PlayConfig, PlayerConfig, TrackingConfig
from bnash.env.layouts import load_layout
from bnash.players import player_label

STUDY_CONF_DIR: Final = Path(__file__).resolve().parents[2] / "conf" / "study"
#: A study's name and a question's id: a folder name, a CSV value and part of an MLflow metric name.
NAME_PATTERN: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
MAX_LIKERT_POINTS: Final = 11  # 0..10 is the widest scale in common use; a wider one is a typo
UTF8_MAX_BYTES_PER_CHAR: Final = 4
MESSAGE_OVERHEAD_BYTES: Final = 512  # the JSON around a free-text answer in one message
RELOAD_GAMES: Final = 2  # games a token may start beyond its schedule: a reload mid-game replays that round
QUIRKY_COOK: Final = "bnash.play.quirky_cook.QuirkyCook"


class QuestionKind(StrEnum):
    """What a post-round question asks for."""

    likert = "likert"  # one point of its scale
    text = "text"  # free text, at most max_chars characters


@dataclass
class LikertScale:
    """The points ``min..max`` of a Likert item, with labels for none, the two ends, or every point."""

    min: int = 1  # the lowest point
    max: int = 7  # the highest point
    labels: list[str] = field(default_factory=list)  # [], [low end, high end], or one per point, low to high

    @property
    def points(self) -> range:
        return range(self.min, self.max + 1)

    def label(self, value: int) -> str:
        """The label of point ``value``: its own, an end's, or the number."""
        if len(self.labels) == len(self.points):
            return self.labels[value - self.min]
        if self.labels and value in (self.min, self.max):
            return self.labels[0 if value == self.min else 1]
        return str(value)


@dataclass
class QuestionConfig:
    """One post-round question, asked after every round of every condition (not after practice)."""

    id: str = ""  # the answer's key in the store and the CSVs; letters, digits, _ and -
    kind: QuestionKind = QuestionKind.likert  # likert or text
    text: str = ""  # the question as the page shows it
    scale: LikertScale | None = None  # a Likert item's scale (required for likert, none for text)
    required: bool = True  # the page does not go on without an answer
    max_chars: int = 1000  # the longest free-text answer, in characters (text)


@dataclass
class PracticeConfig:
    """The practice rounds before the conditions, with one fixed partner (not an analysed condition)."""

    rounds: int = 1  # practice games before the first condition; 0: none
    # Any agent spec; by default the greedy cook (bnash.env.greedy_cook) without pauses or noise.
    partner: PlayerConfig = field(default_factory=lambda: PlayerConfig(
        name="greedy_cook", _target_=QUIRKY_COOK, params={"pause_steps": 0, "noise": 0.0}))
    layout: str | None = None  # None: the study's first layout
    horizon_steps: int | None = None  # steps per practice game; None: the study's horizon_steps


@dataclass
class TextsConfig:
    """The pages before the games, as text files (Markdown), relative to conf/study/ unless absolute."""

    consent: str = "texts/consent.md"  # the consent form; a participant goes on only by agreeing
    instructions: str = "texts/instructions.md"  # how to play, shown before the practice round


@dataclass
class EndConfig:
    """The last page: its text and the completion code a participant reports (e.g. to Prolific)."""

    text: str = "texts/end.md"  # relative to conf/study/ unless absolute
    completion_code: str = ""  # shown on the end page; required


@dataclass
class LimitsConfig:
    """What one participant's client may do; beyond it a request is refused (and logged)."""

    games_per_token: int | None = None  # None: the schedule's games plus RELOAD_GAMES
    message_bytes: int = 8192  # the largest message the server reads
    messages_per_second: float = 40.0  # key presses and answers, per token (a held arrow key repeats ~30/s)


@dataclass
class StudyConfig:
    """``conf/study/<name>.yaml``: the protocol of one study."""

    name: str = ""  # the study's name: its folder under study_dir, and the tag of its games and runs
    conditions: list[PlayerConfig] = field(default_factory=list)  # the agents compared; each needs a distinct label
    rounds_per_condition: int = 2  # games with each condition, one after another
    layouts: list[str] = field(default_factory=lambda: ["cramped_room"])  # round r of a condition plays layouts[r % len]
    horizon_steps: int = 400  # steps per game, as in the 2019 study
    tick_ms: int = 150  # one step every tick_ms (the 2019 web game's rate)
    human_seat: int = 0  # the participant's seat: 0 (blue) or 1 (green)
    models_root: str | None = None  # where shipped names resolve; None: bnash/models
    model_seed: int = 0  # training seed of the agents' models
    practice: PracticeConfig = field(default_factory=PracticeConfig)
    texts: TextsConfig = field(default_factory=TextsConfig)
    questions: list[QuestionConfig] = field(default_factory=list)  # after every round of a condition
    end: EndConfig = field(default_factory=EndConfig)
    open_enrolment: bool = False  # true: anyone who opens the study gets a session; false: only the token links
    limits: LimitsConfig = field(default_factory=LimitsConfig)

    def __post_init__(self) -> None:
        if not NAME_PATTERN.match(self.name):
            raise ValueError(f"study name must be letters, digits, _ or - (a folder name), got {self.name!r}")
        where = f"study {self.name!r}"
        if not self.conditions:
            raise ValueError(f"{where}: conditions is empty; give at least one agent, e.g. [{{kind: bayes_nash}}]")
        if self.rounds_per_condition < 1:
            raise ValueError(f"{where}: rounds_per_condition must be >= 1, got {self.rounds_per_condition}")
        if not self.layouts:
            raise ValueError(f"{where}: layouts is empty; give at least one, e.g. [cramped_room]")
        labels = self.condition_labels
        if len(set(labels)) != len(labels):
            raise ValueError(f"{where}: conditions need distinct labels (set name: on each), got {labels}")
        if self.practice.rounds < 0:
            raise ValueError(f"{where}: practice.rounds must be >= 0, got {self.practice.rounds}")
        self._check_questions(where)
        for what, path in self.text_files().items():
            if not path.is_file():
                raise ValueError(f"{where}: the {what} text file {path} does not exist")
        if not self.end.completion_code.strip():
            raise ValueError(f"{where}: end.completion_code is empty; give the code the end page shows")
        self._check_limits(where)
        self._check_agents(where)

    def _check_questions(self, where: str) -> None:
        ids = [q.id for q in self.questions]
        if len(set(ids)) != len(ids):
            raise ValueError(f"{where}: question ids must be distinct, got {ids}")
        for q in self.questions:
            if not NAME_PATTERN.match(q.id):
                raise ValueError(f"{where}: question id must be letters, digits, _ or -, got {q.id!r}")
            if not q.text.strip():
                raise ValueError(f"{where}: question {q.id!r} has no text")
            if q.kind == QuestionKind.likert:
                if q.scale is None:
                    raise ValueError(f"{where}: Likert question {q.id!r} has no scale; give scale: {{min: 1, max: 7}}")
                n = q.scale.max - q.scale.min + 1
                if not 2 <= n <= MAX_LIKERT_POINTS:
                    raise ValueError(f"{where}: question {q.id!r}: its scale {q.scale.min}..{q.scale.max} must have"
                                     f" 2 to {MAX_LIKERT_POINTS} points")
                if len(q.scale.labels) not in (0, 2, n):
                    raise ValueError(f"{where}: question {q.id!r}: scale.labels has {len(q.scale.labels)} labels;"
                                     f" give none, 2 (the ends) or {n} (one per point)")
            else:
                if q.scale is not None:
                    raise ValueError(f"{where}: question {q.id!r} is free text but has a scale; remove the scale"
                                     " or make it kind: likert")
                if q.max_chars < 1:
                    raise ValueError(f"{where}: question {q.id!r}: max_chars must be >= 1, got {q.max_chars}")

    def _check_limits(self, where: str) -> None:
        limits = self.limits
        if limits.games_per_token is not None and limits.games_per_token < self.num_games:
            raise ValueError(f"{where}: limits.games_per_token {limits.games_per_token} is fewer than the"
                             f" {self.num_games} games of the schedule; give >= {self.num_games} or null")
        if limits.messages_per_second <= 0:
            raise ValueError(f"{where}: limits.messages_per_second must be > 0, got {limits.messages_per_second}")
        longest = max((q.max_chars for q in self.questions if q.kind == QuestionKind.text), default=0)
        needed = longest * UTF8_MAX_BYTES_PER_CHAR + MESSAGE_OVERHEAD_BYTES
        if limits.message_bytes < needed:
            raise ValueError(f"{where}: limits.message_bytes {limits.message_bytes} cannot carry a free-text answer of"
                             f" {longest} characters; give >= {needed} or lower max_chars")

    def _check_agents(self, where: str) -> None:
        from bnash.play.command import check_play  # the server and its aiohttp, only once a study is built

        for layout in [*self.layouts, self.practice_layout]:
            try:
                load_layout(layout)
            except ValueError as err:  # LayoutError lists the known layouts
                raise ValueError(f"{where}: {err}") from err
        try:  # the game's own settings (tick, horizon, seat) once, with an agent that cannot fail
            check_play(self.play_config(PlayerConfig(policy="stay"), self.layouts[0]))
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from err
        pairs = [(f"condition {label!r}", agent, layout, self.horizon_steps)
                 for label, agent in zip(self.condition_labels, self.conditions, strict=True) for layout in self.layouts]
        if self.practice.rounds:
            pairs.append(("practice partner", self.practice.partner, self.practice_layout, self.practice_horizon_steps))
        for what, agent, layout, horizon in pairs:
            try:
                check_play(self.play_config(agent, layout, horizon))
            except ValueError as err:
                raise ValueError(f"{where}: {what}: {err}") from err

    # --- what the other modules read ---
    @property
    def condition_labels(self) -> list[str]:
        """Each condition's label (its ``name``, or the player's default label): how data names it."""
        return [player_label(c) for c in self.conditions]

    @property
    def practice_layout(self) -> str:
        return self.practice.layout or self.layouts[0]

    @property
    def practice_horizon_steps(self) -> int:
        return self.practice.horizon_steps or self.horizon_steps

    @property
    def num_games(self) -> int:
        """Games in one participant's schedule: practice, then every condition's rounds."""
        return self.practice.rounds + len(self.conditions) * self.rounds_per_condition

    @property
    def max_games_per_token(self) -> int:
        """How many games one token may start (limits.games_per_token, or the schedule's plus reloads)."""
        return self.limits.games_per_token or self.num_games + RELOAD_GAMES

    @property
    def likert_questions(self) -> list[QuestionConfig]:
        return [q for q in self.questions if q.kind == QuestionKind.likert]

    def play_config(self, agent: PlayerConfig, layout: str, horizon_steps: int | None = None) -> PlayConfig:
        """One game of the study as ``bnash play``'s config: what :func:`bnash.play.command.check_play`
        turns into the server's :class:`~bnash.play.server.PlaySettings`."""
        return PlayConfig(layout=layout, horizon_steps=horizon_steps or self.horizon_steps, tick_ms=self.tick_ms,
                          human_seat=self.human_seat, agent=agent, models_root=self.models_root,
                          model_seed=self.model_seed)

    def text_files(self) -> dict[str, Path]:
        """``{"consent", "instructions", "end"}``: the pages' text files, resolved."""
        return {"consent": resolve_text(self.texts.consent), "instructions": resolve_text(self.texts.instructions),
                "end": resolve_text(self.end.text)}

    def read_texts(self) -> dict[str, str]:
        """The pages' texts (UTF-8), keyed as :meth:`text_files`."""
        return {what: path.read_text(encoding="utf-8") for what, path in self.text_files().items()}


def resolve_text(path: str) -> Path:
    """A text file's path: as given if absolute, else under :data:`STUDY_CONF_DIR`."""
    p = Path(path).expanduser()
    return p if p.is_absolute() else STUDY_CONF_DIR / p


@dataclass
class StudyCommandConfig:
    """``bnash study run|tokens|export|analyze``: one study, where its files go, and its server.

    Files of a study, under ``study_dir`` (see :mod:`bnash.study.tokens` and :mod:`bnash.study.store`):
    ``tokens.json`` and ``researcher_secret.sha256`` (hashes only), ``study_log.jsonl`` (sessions and
    answers), ``private/`` (mode 0700: the links with their raw tokens and the researcher's secret,
    for the researcher, never read by the server). The games go to the play split of ``data_dir``.
    """

    study: StudyConfig = MISSING  # conf/study/<name>.yaml, chosen with study=<name>
    study_dir: str = "studies"  # this study's files (conf/study.yaml: studies/<study.name>)
    data_dir: str = "data"  # the human-data cache whose play split holds the games (BNASH_DATA_DIR in conf/)
    n: int = 40  # tokens: how many participant links to write
    append: bool = False  # tokens: add n links to an existing list instead of refusing
    overwrite: bool = False  # replace an existing token list, export or analysis (nothing is replaced silently)
    base_url: str = "http://127.0.0.1:8766"  # tokens: where the links point (the study server's address)
    export_dir: str = "export"  # export: the CSVs and the data dictionary (relative: under study_dir)
    analysis_dir: str = "analysis"  # analyze: json, md and png (relative: under study_dir)
    tracking: TrackingConfig = field(default_factory=lambda: TrackingConfig(experiment="bnash-study"))
    # run: the study's server (bnash.study.run checks these before it serves)
    host: str = "127.0.0.1"  # run: this machine only; any other address needs the tokens and the researcher's secret
    port: int = 8766  # run: 0 for any free port (the URL is printed)
    max_games: int = 8  # run: concurrent games (one per participant's tab)
    agent_processes: int = 2  # run: worker processes the agents plan in, besides the server and its recorder
    tile_px: int = 64  # run: side of a grid cell in the game's frames
    seed: int | None = None  # run: seeds every game's agent randomness; None: fresh entropy
    drop_after_s: float = 900.0  # run: a session without a tab or an event this long is marked dropped
    secure_cookie: bool = False  # run: true when participants reach the server over https (TLS in front of it)

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n must be a positive number of links, got {self.n}")
        if self.append and self.overwrite:
            raise ValueError("append and overwrite exclude each other: append adds links, overwrite replaces them")

    def under_study_dir(self, path: str) -> Path:
        """``path`` as given if absolute, else under ``study_dir``."""
        p = Path(path)
        return p if p.is_absolute() else Path(self.study_dir) / p


def register_study_configs(cs: ConfigStore) -> None:
    """The study's schemas in Hydra's ConfigStore: ``study_command_schema`` (conf/study.yaml) and
    ``study_schema`` (a study file's own)."""
    cs.store(name="study_command_schema", node=StudyCommandConfig)
    cs.store(name="study_schema", node=StudyConfig)


def study_record(study: StudyConfig) -> dict[str, Any]:
    """The study's settings as nested params for MLflow and the reports (flattened by tracking)."""
    return {"name": study.name, "conditions": str(study.condition_labels), "rounds_per_condition": study.rounds_per_condition,
            "layouts": str(study.layouts), "horizon_steps": study.horizon_steps, "tick_ms": study.tick_ms,
            "human_seat": study.human_seat, "model_seed": study.model_seed, "practice_rounds": study.practice.rounds,
            "questions": str([q.id for q in study.questions]), "open_enrolment": study.open_enrolment}
