"""``bnash study run study=<name>``: check everything the server needs, then serve the study until stopped.

The checks, each a one-line refusal before any worker starts: the server's settings (port, counts);
beyond loopback, the token list and the researcher's secret (without them anyone who reaches the
port could start sessions or see the progress page); the store (a log of another study, a corrupt
one, or another server holding it); the token list itself. The study's agents, layouts and texts
were checked when its config became a :class:`~bnash.study.schema.StudyConfig` (the check
``bnash play`` makes, on every condition, layout and the practice partner).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Final

import torch

from bnash.env.layouts import load_layout
from bnash.play.access import is_loopback
from bnash.play.command import MAX_PORT, play_agent
from bnash.play.host import serve_until_stopped
from bnash.study.design import participant_schedule, williams_square
from bnash.study.schema import StudyCommandConfig
from bnash.study.server import StudyServer, StudyServerSettings, build_key
from bnash.study.store import StudyStore
from bnash.study.tokens import LINK_PATH, PRIVATE_DIR, SECRET_FILE, SECRET_HASH_FILE, TOKENS_FILE, TokenError, TokenList

COMMAND: Final = "bnash study run"


def check_study_run(cfg: StudyCommandConfig) -> StudyServerSettings:
    """Every setting the server needs, before it starts.

    Raises:
        ValueError: a bad setting, or a host beyond loopback without tokens or the researcher's secret.
        TokenError: a corrupt token list. StudyStoreError: the store cannot open.
    """
    study, study_dir = cfg.study, Path(cfg.study_dir)
    if not 0 <= cfg.port <= MAX_PORT:
        raise ValueError(f"port must be in 0..{MAX_PORT} (0: any free port), got {cfg.port}")
    for key in ("max_games", "agent_processes", "tile_px"):
        if getattr(cfg, key) < 1:
            raise ValueError(f"{key} must be a positive integer, got {getattr(cfg, key)}")
    if cfg.drop_after_s <= 0:
        raise ValueError(f"drop_after_s must be > 0 seconds, got {cfg.drop_after_s}")
    has_tokens = (study_dir / TOKENS_FILE).is_file()
    has_secret = (study_dir / SECRET_HASH_FILE).is_file()
    if not is_loopback(cfg.host) and not (has_tokens and has_secret):
        missing = " and no ".join(m for m, have in (("participant tokens", has_tokens), ("researcher's secret", has_secret))
                                  if not have)
        raise ValueError(f"host={cfg.host} serves beyond this machine, and study {study.name!r} has no {missing} in"
                         f" {study_dir}: write them with `bnash study tokens study={study.name} n=<count>`, or use"
                         " host=127.0.0.1; the server speaks plain HTTP, so put TLS in front of it (see the README)")
    tokens = TokenList.load(study_dir) if has_tokens else None
    if tokens is not None and tokens.study != study.name:
        raise TokenError(f"{study_dir / TOKENS_FILE} is study {tokens.study!r}'s, not {study.name!r}'s")
    with StudyStore(study_dir, study):  # replays the log: a corrupt one, another study's or a live server's stops here
        pass
    agents, layouts = {}, {}
    for participant in range(len(williams_square(len(study.conditions)))):  # every row: every (condition, layout)
        for rnd in participant_schedule(study, participant):
            layouts[rnd.layout] = load_layout(rnd.layout)
            agent = study.practice.partner if rnd.practice else study.conditions[rnd.condition or 0]
            agents[build_key(rnd)] = play_agent(study.play_config(agent, rnd.layout, rnd.horizon_steps), layouts[rnd.layout])
    return StudyServerSettings(
        study=study, study_dir=study_dir, data_dir=Path(cfg.data_dir), agents=agents, layouts=layouts, tokens=tokens,
        researcher=has_secret, tile_px=cfg.tile_px, max_games=cfg.max_games, agent_processes=cfg.agent_processes,
        seed=cfg.seed, drop_after_s=cfg.drop_after_s, secure_cookie=cfg.secure_cookie, texts=study.read_texts())


def run_command(cfg: StudyCommandConfig, settings: StudyServerSettings | None = None) -> None:
    """``bnash study run``: serve the study on ``cfg.host:cfg.port`` until SIGINT or SIGTERM."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    torch.set_num_threads(1)  # the server draws frames; the agents plan in workers with a thread each
    settings = check_study_run(cfg) if settings is None else settings
    study = settings.study
    server = StudyServer(settings)

    def ready(url: str) -> None:
        access = ("every page asks for a participant's link or the researcher's secret"
                  if not is_loopback(cfg.host) else "this machine only")
        enrol = "anyone who opens /study gets a session (open enrolment)" if study.open_enrolment else \
            f"only the links of `bnash study tokens` start a session ({0 if settings.tokens is None else len(settings.tokens)}" \
            " tokens)"
        secret_file = settings.study_dir / PRIVATE_DIR / SECRET_FILE
        secret = (f"the researcher's page is {url}researcher?key=<the secret in {secret_file}>"
                  if settings.researcher else "no researcher's secret yet: `bnash study tokens` makes one")
        print(f"{COMMAND}: serving {url} (study {study.name!r}, {len(study.conditions)} conditions, {study.num_games} games"
              f" per participant; {access}); {enrol}, each at {LINK_PATH}?token=...; {secret}. Sessions in"
              f" {settings.study_dir}, games in the play split of {settings.data_dir}. Ctrl-C stops.", flush=True)

    serve_until_stopped(COMMAND, server.serve, cfg.host, cfg.port, ready)
