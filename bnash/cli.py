"""The ``bnash`` command. Thin entry points: compose the config, convert it, call library code.

Every subcommand that does work is a Hydra app, so ``key=value`` overrides and ``--multirun``
work after the subcommand words, e.g. ``bnash data replay layouts=[cramped_room]``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from bnash.config import DataFetchConfig, DataReplayConfig, register_configs

CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")

register_configs()


def _to_object(cfg: DictConfig) -> object:
    return OmegaConf.to_object(cfg)


@hydra.main(config_path=CONF_DIR, config_name="data_fetch", version_base="1.3")
def data_fetch(cfg: DictConfig) -> None:
    from bnash.data.fetch import fetch_human_data
    from bnash.data.trials import HumanDataError

    conf = _to_object(cfg)
    assert isinstance(conf, DataFetchConfig)
    try:
        manifest = fetch_human_data(conf.data_dir, conf.source_path, tuple(conf.layouts))
    except HumanDataError as err:
        sys.exit(f"bnash data fetch: {err}")
    print(f"human data cache written: {manifest}")


@hydra.main(config_path=CONF_DIR, config_name="data_replay", version_base="1.3")
def data_replay(cfg: DictConfig) -> None:
    from bnash.data.replay import replay
    from bnash.data.trials import HumanDataError, load_trials

    conf = _to_object(cfg)
    assert isinstance(conf, DataReplayConfig)
    exact = True
    try:
        for split in conf.splits:
            for layout in conf.layouts:
                report = replay(load_trials(conf.data_dir, layout, split))
                print(report.line(), flush=True)
                if not report.exact:
                    exact = False
                    print(f"first mismatch: {report.first_mismatch}")
    except HumanDataError as err:
        sys.exit(f"bnash data replay: {err}")
    if not exact:
        sys.exit("bnash data replay: some transitions did not replay exactly")


COMMANDS: dict[tuple[str, ...], tuple[Callable[[], None], str]] = {
    ("data", "fetch"): (data_fetch, "download the 2019 human-human trials into the bnash cache"),
    ("data", "replay"): (data_replay, "replay every logged human transition through the simulator"),
}


def _usage() -> str:
    lines = ["usage: bnash <command> [key=value ...] [--multirun]", "", "commands:"]
    lines += [f"  {' '.join(words):<16} {text}" for words, (_, text) in COMMANDS.items()]
    lines += ["", "Hydra's own flags work after the command, e.g. `bnash data replay --cfg job`."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Dispatch ``bnash <words> [overrides]`` to the Hydra app of those words."""
    args = list(sys.argv[1:] if argv is None else argv)
    for words, (app, _) in COMMANDS.items():
        if tuple(args[: len(words)]) == words:
            # Hydra reads its overrides from sys.argv; hand it only what follows the command.
            sys.argv = [f"bnash {' '.join(words)}", *args[len(words) :]]
            app()
            return
    if args and args[0] not in ("-h", "--help"):
        sys.exit(f"bnash: unknown command {' '.join(args[:2])!r}\n\n{_usage()}")
    print(_usage())


if __name__ == "__main__":
    main()
