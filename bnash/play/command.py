"""``bnash play``: check the settings, build the agent once, then serve the page until stopped."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from bnash.config import PlayConfig, PlayerConfig
from bnash.env.layouts import Layout, load_layout
from bnash.play.access import check_exposure, secret_from_env
from bnash.play.host import serve_until_stopped
from bnash.play.server import PlayServer, PlaySettings
from bnash.play.workers import AgentBuild
from bnash.players import is_bayes_nash, player_label

MIN_TICK_MS = 10  # below this the page cannot draw every frame
MAX_PORT = 65535
KEY_HINT = " Every page asks for the secret: open the URL with ?key=<the value of BNASH_PLAY_SECRET>."


def agent_label(cfg: PlayerConfig) -> str:
    """The agent as the page names it: the player's label, with a Bayes-Nash agent's types, k and H."""
    if not is_bayes_nash(cfg):
        return player_label(cfg)
    types = ", ".join(map(str, cfg.types))
    return f"{cfg.name or 'Bayes-Nash'} (types {types}; k={cfg.bayes_nash.k}, H={cfg.bayes_nash.plan_steps})"


@dataclass(frozen=True)
class PlayAgent:
    """An agent as a server plays it: how a worker builds it, its spec as every trial records it, and
    its label on the page."""

    build: AgentBuild
    spec: dict[str, Any]
    label: str


def play_agent(cfg: PlayConfig, layout: Layout) -> PlayAgent:
    """The agent of ``cfg`` on ``layout`` (not built: :func:`check_play` builds it once to check it)."""
    build = AgentBuild(cfg.agent, cfg.models_root, layout.name, cfg.model_seed, cfg.horizon_steps)
    recorded: dict[str, Any] = dataclasses.asdict(cfg.agent) | {"model_seed": cfg.model_seed, "models_root": cfg.models_root}
    return PlayAgent(build, recorded, agent_label(cfg.agent))


def check_play(cfg: PlayConfig) -> PlaySettings:
    """Every setting and the agent itself, before the server starts; a bad one raises ValueError
    (or the loader's own error) naming it and what is allowed."""
    layout = load_layout(cfg.layout)  # LayoutError lists the known layouts
    if cfg.horizon_steps < 1:
        raise ValueError(f"horizon_steps must be a positive number of steps, got {cfg.horizon_steps}")
    if cfg.tick_ms < MIN_TICK_MS:
        raise ValueError(f"tick_ms must be at least {MIN_TICK_MS}, got {cfg.tick_ms}")
    if cfg.human_seat not in (0, 1):
        raise ValueError(f"human_seat must be 0 (blue, player 0) or 1 (green, player 1), got {cfg.human_seat}")
    if not 0 <= cfg.port <= MAX_PORT:
        raise ValueError(f"port must be in 0..{MAX_PORT} (0: any free port), got {cfg.port}")
    for key in ("max_games", "agent_processes", "tile_px"):
        if getattr(cfg, key) < 1:
            raise ValueError(f"{key} must be a positive integer, got {getattr(cfg, key)}")
    secret = secret_from_env()
    check_exposure(cfg.host, secret)  # beyond loopback, only with a secret that every route asks for
    agent = play_agent(cfg, layout)
    try:
        agent.build.make()  # an unknown spec, a missing model or a bad setting stops here, not in a tab
    except (ValueError, FileNotFoundError) as err:
        raise ValueError(f"agent {agent.label!r}: {err}") from err
    return PlaySettings(layout=layout, build=agent.build, agent_spec=agent.spec, agent_label=agent.label,
                        human_seat=cfg.human_seat, horizon_steps=cfg.horizon_steps, tick_ms=cfg.tick_ms,
                        tile_px=cfg.tile_px, max_games=cfg.max_games, agent_processes=cfg.agent_processes,
                        data_dir=Path(cfg.data_dir), seed=cfg.seed, secret=secret)


def play_command(cfg: PlayConfig, settings: PlaySettings | None = None) -> None:
    """``bnash play``: serve the game on ``cfg.host:cfg.port`` until SIGINT or SIGTERM."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    torch.set_num_threads(1)  # the server draws frames; the agents plan in workers with a thread each
    settings = check_play(cfg) if settings is None else settings
    server = PlayServer(settings)

    def ready(url: str) -> None:
        print(f"bnash play: serving {url} ({settings.layout.name}, {settings.tick_ms} ms ticks, {settings.horizon_steps}"
              f" steps, you are player {settings.human_seat}; partner {settings.agent_label}); trials go to the play split"
              f" of {settings.data_dir}.{KEY_HINT if settings.secret else ''} Ctrl-C stops.", flush=True)

    serve_until_stopped("bnash play", server.serve, cfg.host, cfg.port, ready)
