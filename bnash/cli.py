"""The ``bnash`` command. Thin entry points: compose the config, convert it, call library code.

Every subcommand that does work is a Hydra app, so ``key=value`` overrides and ``--multirun``
work after the subcommand words, e.g. ``bnash data replay layouts=[cramped_room]``.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import hydra
from omegaconf import DictConfig, OmegaConf

from bnash.config import (
    BCTrainConfig,
    CrossplayConfig,
    DataFetchConfig,
    DataReplayConfig,
    EvaluateConfig,
    ExperimentConfig,
    PipelineConfig,
    PlayConfig,
    PopulationConfig,
    PPOTrainConfig,
    TrackingServeConfig,
    TrainPartnersConfig,
    register_configs,
)
from bnash.study.schema import StudyCommandConfig

CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")

register_configs()

T = TypeVar("T")
R = TypeVar("R")
_HYDRA_FULL_ERROR = "HYDRA_FULL_ERROR"  # Hydra's switch: raise a failed composition instead of reporting it


def _to_object(cfg: DictConfig) -> object:
    """The typed config; a value a schema's range check (``__post_init__``) refuses ends the command
    with its one line."""
    try:
        return OmegaConf.to_object(cfg)
    except ValueError as err:
        command = sys.argv[0] if sys.argv and sys.argv[0].startswith("bnash") else "bnash"  # main() sets it
        sys.exit(f"{command}: {err}")


@hydra.main(config_path=CONF_DIR, config_name="data_fetch", version_base="1.3")
def data_fetch(cfg: DictConfig) -> None:
    from bnash.data.fetch import fetch_human_data
    from bnash.data.trials import HumanDataError

    conf = _to_object(cfg)
    assert isinstance(conf, DataFetchConfig)
    try:
        manifest = fetch_human_data(conf.data_dir, conf.source_path, tuple(conf.layouts), trust_source=conf.trust_source)
    except HumanDataError as err:
        sys.exit(f"bnash data fetch: {err}")
    print(f"human data cache written: {manifest}")


@hydra.main(config_path=CONF_DIR, config_name="data_replay", version_base="1.3")
def data_replay(cfg: DictConfig) -> None:
    from bnash.data.fetch import check_layouts
    from bnash.data.replay import replay
    from bnash.data.trials import PLAY_SPLIT, HumanDataError, load_trials, read_manifest
    from bnash.env.layouts import load_layout

    conf = _to_object(cfg)
    assert isinstance(conf, DataReplayConfig)
    exact = True
    try:
        check_layouts(conf.layouts)  # every name before the first replay
        for split in conf.splits:
            for layout in conf.layouts:
                if split == PLAY_SPLIT and PLAY_SPLIT not in read_manifest(conf.data_dir)["layouts"].get(
                        load_layout(layout).name, {}):
                    print(f"{layout:>22} {split:>5}: no games played yet", flush=True)  # played layouts only
                    continue
                report = replay(load_trials(conf.data_dir, layout, split))
                print(report.line(), flush=True)
                if not report.exact:
                    exact = False
                    print(f"first mismatch: {report.first_mismatch}")
    except HumanDataError as err:
        sys.exit(f"bnash data replay: {err}")
    if not exact:
        sys.exit("bnash data replay: some transitions did not replay exactly")


def _fail_fast(command: str, check: Callable[[], T]) -> T:
    """Run ``check`` before any work starts and return its result; a bad value ends the command
    with its message."""
    from bnash.data.trials import HumanDataError
    from bnash.env.layouts import LayoutError
    from bnash.policies.artifact import PolicyArtifactError
    from bnash.train.ppo import TrainingError

    try:
        return check()
    except (TrainingError, LayoutError, PolicyArtifactError, HumanDataError, ValueError) as err:
        sys.exit(f"bnash {command}: {err}")


def _sweep_job() -> tuple[str | None, str | None]:
    """In a sweep's job: its key (its overrides) and the sweep's parent run; else (None, None)."""
    from hydra.core.hydra_config import HydraConfig

    from bnash import sweeps

    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode is None or hydra_cfg.mode.name != "MULTIRUN":
        return None, None
    return sweeps.job_key(list(hydra_cfg.overrides.task)), sweeps.parent_run_id()


def _train_single(command: str, cfg: DictConfig) -> None:
    """A PPO training command; in a sweep, one keyed job that a re-run resumes (bnash.train.ppo.sweep_job)."""
    from bnash.runtime.ray_session import ray_session
    from bnash.train.ppo import check_config, train_ppo
    from bnash.train.ppo.sweep_job import end_replaced, plan_job

    conf = _to_object(cfg)
    assert isinstance(conf, PPOTrainConfig)
    job_key, parent_run_id = _sweep_job()
    plan = None
    if job_key is not None and parent_run_id is not None:
        checked = conf
        plan = _fail_fast(command, lambda: plan_job(checked, job_key, parent_run_id))
        if plan.done_run_id is not None:
            print(f"skipping {conf.name}: an earlier attempt's run {plan.done_run_id} FINISHED")
            return
        conf = plan.cfg
    else:
        _fail_fast(command, lambda: check_config(conf))
    with ray_session(conf.ray, conf.torch_threads):
        summary = train_ppo(conf, parent_run_id=parent_run_id, tags=plan.tags if plan else None)
    if plan is not None:
        end_replaced(plan)
    print(f"{summary['name']}: {summary['policy_path']}")


@hydra.main(config_path=CONF_DIR, config_name="train_sp", version_base="1.3")
def train_sp(cfg: DictConfig) -> None:
    _train_single("train sp", cfg)


@hydra.main(config_path=CONF_DIR, config_name="train_ppo_bc", version_base="1.3")
def train_ppo_bc(cfg: DictConfig) -> None:
    _train_single("train ppo_bc", cfg)


@hydra.main(config_path=CONF_DIR, config_name="train_noop", version_base="1.3")
def train_noop(cfg: DictConfig) -> None:
    from bnash.runtime.ray_session import ray_session
    from bnash.train.population import check_population, train_population

    conf = _to_object(cfg)
    assert isinstance(conf, PopulationConfig)
    _fail_fast("train noop", lambda: check_population(conf))
    with ray_session(conf.ray, conf.torch_threads):
        train_population(conf)


@hydra.main(config_path=CONF_DIR, config_name="train_partners", version_base="1.3")
def train_partners(cfg: DictConfig) -> None:
    from bnash.runtime.ray_session import ray_session
    from bnash.train.population import check_population, train_population
    from bnash.train.ppo import check_config, train_ppo

    conf = _to_object(cfg)
    assert isinstance(conf, TrainPartnersConfig)
    # Both stages before either starts; the population's partner is the PPO_SP the first stage
    # writes, so that file itself is checked once it exists.
    def check() -> None:
        check_config(conf.sp)
        check_population(conf.noop, [conf.noop.partner_policy])

    _fail_fast("train partners", check)
    with ray_session(conf.sp.ray, conf.sp.torch_threads):
        train_ppo(conf.sp)
        _fail_fast("train partners", lambda: check_population(conf.noop))
        train_population(conf.noop)


@hydra.main(config_path=CONF_DIR, config_name="train_bc", version_base="1.3")
def train_bc(cfg: DictConfig) -> None:
    # Not _fail_fast: that imports the PPO trainer and with it Ray, which BC does not need.
    from bnash.data.trials import HumanDataError
    from bnash.env.layouts import LayoutError
    from bnash.train.bc import check_config, train_human_models

    conf = _to_object(cfg)
    assert isinstance(conf, BCTrainConfig)
    try:
        check_config(conf)
    except (HumanDataError, LayoutError, ValueError) as err:
        sys.exit(f"bnash train bc: {err}")
    for summary in train_human_models(conf):
        print(f"{summary['model']}: {summary['policy_path']}")


def _check_evaluation(conf: EvaluateConfig | ExperimentConfig | CrossplayConfig) -> None:
    """What every evaluation command checks first: the game, where Ray runs, where MLflow writes."""
    from bnash import tracking
    from bnash.runtime.ray_session import check_ray_config

    check_ray_config(conf.ray)
    tracking.check_root(conf.tracking.root)


@hydra.main(config_path=CONF_DIR, config_name="evaluate", version_base="1.3")
def evaluate(cfg: DictConfig) -> None:
    from bnash.evaluate.evaluation import evaluate_command, evaluate_players
    from bnash.evaluate.pairings import check_players
    from bnash.runtime.ray_session import ray_session

    conf = _to_object(cfg)
    assert isinstance(conf, EvaluateConfig)

    def check() -> None:
        _check_evaluation(conf)
        check_players(conf.env.layout, list(evaluate_players(conf)), conf.seeds, conf.episodes_per_seed)

    _fail_fast("evaluate", check)
    job_key, parent_run_id = _sweep_job()
    with ray_session(conf.ray) if conf.parallel and job_key is None else contextlib.nullcontext():
        summary = evaluate_command(conf, job_key=job_key, parent_run_id=parent_run_id)
    print(json.dumps(summary))


@hydra.main(config_path=CONF_DIR, config_name="experiment", version_base="1.3")
def experiment(cfg: DictConfig) -> None:
    from bnash.evaluate.experiment import experiment_command, experiment_specs

    conf = _to_object(cfg)
    assert isinstance(conf, ExperimentConfig)
    results = _checked_run("experiment", conf, lambda: experiment_specs(conf),
                           lambda specs: experiment_command(conf, specs=specs))
    print(json.dumps(_flat_results(results)))


def _checked_run(command: str, conf: ExperimentConfig | CrossplayConfig, plan: Callable[[], T],
                 run: Callable[[T], R]) -> R:
    """The commands that evaluate many pairings: :func:`_check_evaluation` and ``plan()`` before any
    work (a bad value ends the command in one line), then ``run`` on the plan, in a Ray session with
    ``conf.parallel``."""
    from bnash.runtime.ray_session import ray_session

    def check() -> T:
        _check_evaluation(conf)
        return plan()

    planned = _fail_fast(command, check)
    with ray_session(conf.ray) if conf.parallel else contextlib.nullcontext():
        return run(planned)


def _flat_results(results: dict) -> dict:
    """``{"<experiment>/<condition>/<agent>": {"mean", "stderr"}, "model_seeds": [...]}``, the main
    job's JSON line; ``model_seeds`` are the training seeds played, per episode seed (every agent's)."""
    entries = [v for conds in results.values() for agents in conds.values() for v in agents.values()]
    line: dict[str, Any] = {
        f"{exp}/{cond}/{agent}": {"mean": round(v["mean"], 2), "stderr": round(v["stderr"], 2)}
        for exp, conds in results.items()
        for cond, agents in conds.items()
        for agent, v in agents.items()
    }
    line["model_seeds"] = entries[0]["model_seeds"] if entries else []
    return line


@hydra.main(config_path=CONF_DIR, config_name="crossplay", version_base="1.3")
def crossplay(cfg: DictConfig) -> None:
    from bnash.evaluate.crossplay import crossplay_command, plan_crossplay

    conf = _to_object(cfg)
    assert isinstance(conf, CrossplayConfig)
    print(json.dumps(_checked_run("crossplay", conf, lambda: plan_crossplay(conf),
                                  lambda plan: crossplay_command(conf, plan))))


@hydra.main(config_path=CONF_DIR, config_name="play", version_base="1.3")
def play(cfg: DictConfig) -> None:
    # Not _fail_fast: that imports the PPO trainer and with it Ray, which play does not need.
    from bnash.play.command import check_play, play_command

    conf = _to_object(cfg)
    assert isinstance(conf, PlayConfig)
    try:
        settings = check_play(conf)  # an unknown agent or layout stops here, before the server starts
    except ValueError as err:  # LayoutError, UnknownPolicyError and PolicyArtifactError among them
        sys.exit(f"bnash play: {err}")
    play_command(conf, settings)


@hydra.main(config_path=CONF_DIR, config_name="pipeline", version_base="1.3")
def pipeline(cfg: DictConfig) -> None:
    from bnash.evaluate.pairings import EvaluationConfigError
    from bnash.pipeline import check_pipeline, run_pipeline
    from bnash.runtime.ray_session import ray_session

    conf = _to_object(cfg)
    assert isinstance(conf, PipelineConfig)
    _fail_fast("pipeline", lambda: check_pipeline(conf))
    try:
        with ray_session(conf.ray):
            results = run_pipeline(conf)
    except EvaluationConfigError as err:
        sys.exit(f"bnash pipeline: {err}")
    print(json.dumps(_flat_results(results)))


@hydra.main(config_path=CONF_DIR, config_name="tracking_serve", version_base="1.3")
def tracking_serve(cfg: DictConfig) -> None:
    import signal
    import threading

    from bnash.runtime.tracking_server import DB_URI_ENV, TrackingServer, TrackingServerError

    conf = _to_object(cfg)
    assert isinstance(conf, TrackingServeConfig)
    server = TrackingServer(Path(conf.state_dir), host=conf.host, port=conf.port,
                            db_uri=os.environ.get(DB_URI_ENV) or None, workers=conf.workers,
                            default_permission=conf.default_permission.value, pg_user=conf.pg_user,
                            postgres_bin=conf.postgres_bin)
    try:
        url = server.start()
    except TrackingServerError as err:
        sys.exit(f"bnash tracking serve: {err}")
    user = os.environ["MLFLOW_TRACKING_USERNAME"]
    print(f"bnash tracking server at {url}: every request needs MLflow basic auth (admin {user}, password not shown)",
          flush=True)
    state = Path(conf.state_dir).resolve()
    backend = f"the database in {DB_URI_ENV}" if os.environ.get(DB_URI_ENV) else f"PostgreSQL in {state / 'postgres'}"
    print(f"  backend: {backend}; artifacts proxied to {state / 'artifacts'}", flush=True)
    print(f"  jobs log to it with tracking.root={url} and the account in MLFLOW_TRACKING_USERNAME /"
          " MLFLOW_TRACKING_PASSWORD; Ctrl-C stops it", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(1.0):
            if server.exited():
                sys.exit("bnash tracking serve: the MLflow server exited (see its log in state_dir)")
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


# --- bnash study: the commands around a study's server (bnash/study/); `study run` serves it ---


def _study_command(command: str, cfg: DictConfig, run: Callable[[StudyCommandConfig], object]) -> None:
    """A ``bnash study`` command: the study checked whole (one line if not), then ``run``; a refusal
    of the study's modules (an existing file, no data yet, a tracking root it cannot write) ends it
    in one line."""
    from bnash.data.trials import HumanDataError
    from bnash.study.analyze import StudyAnalysisError
    from bnash.study.store import StudyStoreError
    from bnash.study.tokens import TokenError
    from bnash.tracking import TrackingError

    conf = _to_object(cfg)
    assert isinstance(conf, StudyCommandConfig)
    try:
        run(conf)
    except (TokenError, StudyStoreError, StudyAnalysisError, HumanDataError, TrackingError, FileExistsError) as err:
        sys.exit(f"bnash {command}: {err}")


@hydra.main(config_path=CONF_DIR, config_name="study", version_base="1.3")
def study_run(cfg: DictConfig) -> None:
    # Not _study_command's: a refusal here is a setting or the exposure, before any worker starts.
    from bnash.study.run import COMMAND, check_study_run, run_command
    from bnash.study.store import StudyStoreError
    from bnash.study.tokens import TokenError

    conf = _to_object(cfg)  # the study's agents, layouts and texts are checked here
    assert isinstance(conf, StudyCommandConfig)
    try:
        settings = check_study_run(conf)
    except (ValueError, TokenError, StudyStoreError) as err:
        sys.exit(f"{COMMAND}: {err}")
    run_command(conf, settings)


@hydra.main(config_path=CONF_DIR, config_name="study", version_base="1.3")
def study_tokens(cfg: DictConfig) -> None:
    from bnash.study.tokens import tokens_command

    _study_command("study tokens", cfg, tokens_command)


@hydra.main(config_path=CONF_DIR, config_name="study", version_base="1.3")
def study_export(cfg: DictConfig) -> None:
    from bnash.study.export import export_command

    _study_command("study export", cfg, export_command)


@hydra.main(config_path=CONF_DIR, config_name="study", version_base="1.3")
def study_analyze(cfg: DictConfig) -> None:
    from bnash.study.analyze import analyze_command

    _study_command("study analyze", cfg, analyze_command)


COMMANDS: dict[tuple[str, ...], tuple[Callable[[], None], str]] = {
    ("data", "fetch"): (data_fetch, "download the 2019 human-human trials into the bnash cache"),
    ("data", "replay"): (data_replay, "replay every logged human transition through the simulator"),
    ("train", "sp"): (train_sp, "train PPO_SP by self-play (RLlib multi-agent PPO)"),
    ("train", "noop"): (train_noop, "train the PPO_noop^p population in parallel on Ray"),
    ("train", "partners"): (train_partners, "train PPO_SP, then the PPO_noop^p population with it"),
    ("evaluate",): (evaluate, "evaluate an agent with a partner over seeds and both positions"),
    ("experiment",): (experiment, "run the paper's experiments on the shipped models (the main job)"),
    ("crossplay",): (crossplay, "every agent with every partner, both seats over seeds: a heatmap and tables"),
    ("pipeline",): (pipeline, "data, every training run, then both experiments, for one or more seeds"),
    ("train", "ppo_bc"): (train_ppo_bc, "train PPO_BC: PPO with a frozen BC partner"),
    ("train", "bc"): (train_bc, "behaviour-clone the human trials: BC (train split) and H_proxy (test split)"),
    ("tracking", "serve"): (tracking_serve, "a shared MLflow server on PostgreSQL with basic auth, for clusters"),
    ("play",): (play, "play with an agent in the browser, its belief live; records the play split"),
    ("study", "run"): (study_run, "serve a user study: token links, consent, practice, the conditions, questions"),
    ("study", "tokens"): (study_tokens, "write a study's single-use participant links (conf/study/<name>.yaml)"),
    ("study", "export"): (study_export, "a study's sessions, games and answers as CSVs, with a data dictionary"),
    ("study", "analyze"): (study_analyze, "a study's returns and answers per condition, paired tests, order effects"),
}


def _usage() -> str:
    lines = ["usage: bnash <command> [key=value ...] [--multirun]", "", "commands:"]
    lines += [f"  {' '.join(words):<16} {text}" for words, (_, text) in COMMANDS.items()]
    lines += ["", "Hydra's own flags work after the command, e.g. `bnash data replay --cfg job`."]
    return "\n".join(lines)


# Settings renamed since a release: a config that still says the old name is told the new one.
RENAMED_SETTINGS = {"bayes_nash.horizon": "bayes_nash.plan_steps"}


def _run_app(command: str, app: Callable[[], None]) -> None:
    """Run a Hydra app. A config that does not compose (an unknown key, a value of the wrong type or
    outside an enum's names) ends the command with one line naming it, as every other bad value does."""
    from hydra.errors import ConfigCompositionException, OverrideParseException

    if os.environ.get(_HYDRA_FULL_ERROR):  # the user asked for Hydra's own report, with its stack trace
        app()
        return
    os.environ[_HYDRA_FULL_ERROR] = "1"  # Hydra raises then, rather than printing its report and exiting
    try:
        app()
    except OverrideParseException as err:
        # Hydra's grammar reads an unquoted noop(ppo_sp,0.5) as a call of a function of its own.
        lines = [line.strip() for line in err.message.splitlines() if line.strip()]
        reason = lines[1] if len(lines) > 1 else lines[0] if lines else ""
        key, _, value = err.override.partition("=")
        hint = f"; quote a spec with parentheses for Hydra: {key}='\"{value}\"'" if "(" in value else ""
        sys.exit(f"bnash {command}: cannot read the override {err.override}: {reason}{hint}")
    except ConfigCompositionException as err:
        what = " ".join(line.strip() for line in str(err).splitlines() if line.strip())
        why = str(err.__cause__ or "").strip().splitlines()[:1]  # OmegaConf's reason; its key and type follow
        renamed = next((f"; {old} is now {new}" for old, new in RENAMED_SETTINGS.items()
                        if f"Key '{old.rsplit('.', 1)[1]}' not in 'BayesNashSettings'" in " ".join(why)), "")
        sys.exit(f"bnash {command}: {': '.join([what, *why])}{renamed}")
    except RuntimeError as err:
        from bnash.runtime.ray_session import RaySessionError  # Ray itself only on this path

        if isinstance(err, RaySessionError):  # a cluster that refused the token, say: one line, no trace
            sys.exit(f"bnash {command}: {err}")
        raise
    finally:
        os.environ.pop(_HYDRA_FULL_ERROR, None)


def main(argv: list[str] | None = None) -> None:
    """Dispatch ``bnash <words> [overrides]`` to the Hydra app of those words."""
    args = list(sys.argv[1:] if argv is None else argv)
    for words, (app, _) in COMMANDS.items():
        if tuple(args[: len(words)]) == words:
            # Hydra reads its overrides from sys.argv; hand it only what follows the command.
            sys.argv = [f"bnash {' '.join(words)}", *args[len(words) :]]
            _run_app(" ".join(words), app)
            return
    if args and args[0] not in ("-h", "--help"):
        sys.exit(f"bnash: unknown command {' '.join(args[:2])!r}\n\n{_usage()}")
    print(_usage())


if __name__ == "__main__":
    main()
