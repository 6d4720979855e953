"""Checkpoints and resume: where a run stands (``progress.json``), and the hashes that make a checkpoint safe to restore.

Restoring an RLlib checkpoint unpickles its files, and a pickle can run any code, so every
checkpoint's files are hashed when it is written: the hashes go into ``progress.json`` and their
digest into the MLflow run (tag ``bnash.checkpoint_sha256``), and ``resume=true`` restores only a
checkpoint whose files match both. A checkpoint is written beside the live one and swapped in, so at
every point a SIGKILL may strike ``progress.json`` names a whole checkpoint. Nothing is overwritten
without ``overwrite=true``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bnash import tracking
from bnash.config import PPOTrainConfig
from bnash.env.layouts import load_layout
from bnash.files import write_text_whole
from bnash.train.ppo.errors import TrainingError
from bnash.train.ppo.rllib_config import net_spec

PROGRESS_FILE = "progress.json"
CHECKPOINT_DIR = "checkpoint"  # the last committed checkpoint ...
_CHECKPOINT_NEW, _CHECKPOINT_OLD = "checkpoint.tmp", "checkpoint.old"  # ... and the two sides of a swap
CHECKPOINT_TAG = "bnash.checkpoint_sha256"  # MLflow tag: the digests of the newest two checkpoints


@dataclass
class Progress:
    """Where a run stands: what ``progress.json`` records with each checkpoint (zeros for a new run).

    Attributes:
        iteration: PPO iterations done.
        env_steps: env steps sampled.
        elapsed_s: training wall-clock, summed over every process that trained the run.
        history: one entry per iteration, ``env_steps``, ``elapsed_s`` and the ``train/...`` metrics.
        mlflow_run_id: the run's MLflow run (None before it has one).
        checkpoint_sha256: the digest of the checkpoint it names ("" before the first).
    """

    iteration: int = 0
    env_steps: int = 0
    elapsed_s: float = 0.0
    history: list[dict[str, float]] = field(default_factory=list)
    mlflow_run_id: str | None = None
    checkpoint_sha256: str = ""

    @classmethod
    def read(cls, run_dir: str | Path) -> Progress:
        saved = json.loads((Path(run_dir) / PROGRESS_FILE).read_text())
        return cls(iteration=int(saved.get("iteration", 0)), env_steps=int(saved.get("env_steps", 0)),
                   elapsed_s=float(saved.get("elapsed_s", 0.0)), history=saved.get("history", []),
                   mlflow_run_id=saved.get("mlflow_run_id"),
                   checkpoint_sha256=str(saved.get("checkpoint", {}).get("sha256", "")))


def start_run_dir(cfg: PPOTrainConfig) -> tuple[Progress, Path | None]:
    """Where training starts: with ``resume``, the progress and the verified checkpoint folder of
    ``run_dir``; else a ``run_dir`` cleared of an earlier run (which :func:`check_config` refused
    without ``overwrite=true``), with nothing to restore."""
    run_dir = Path(cfg.run_dir)
    if cfg.resume:
        return Progress.read(run_dir), verified_checkpoint(cfg)
    clear_checkpoints(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    return Progress(), None


def clear_checkpoints(run_dir: Path) -> None:
    """Delete ``run_dir``'s checkpoint folders and progress file (the caller checked it may)."""
    for name in (CHECKPOINT_DIR, _CHECKPOINT_OLD, _CHECKPOINT_NEW):
        shutil.rmtree(run_dir / name, ignore_errors=True)
    (run_dir / PROGRESS_FILE).unlink(missing_ok=True)


def check_resumable(cfg: PPOTrainConfig) -> None:
    """``resume=true``: ``run_dir`` holds a progress file, for this layout and network, and a checkpoint
    that passes :func:`verified_checkpoint`."""
    progress = Path(cfg.run_dir) / PROGRESS_FILE
    if not progress.is_file():
        raise TrainingError(f"resume=true but {progress} does not exist: nothing to resume from")
    try:
        saved = json.loads(progress.read_text())
    except json.JSONDecodeError as err:
        raise TrainingError(f"checkpoint progress file {progress} is corrupt: {err}") from err
    # Progress files written before train.runner existed came from RLlib's stock runner.
    if saved.get("runner", "rllib") != cfg.train.runner:
        raise TrainingError(
            f"checkpoint in {cfg.run_dir} was trained with train.runner={saved.get('runner', 'rllib')!r}, whose"
            f" modules differ from train.runner={str(cfg.train.runner)!r}: resume with train.runner="
            f"{saved.get('runner', 'rllib')}, or overwrite=true to start over"
        )
    if saved.get("net_spec") != net_spec(cfg).to_dict() or saved.get("layout") != load_layout(cfg.env.layout).name:
        raise TrainingError(
            f"checkpoint in {cfg.run_dir} is incompatible: it was trained for layout {saved.get('layout')!r} with"
            f" network {saved.get('net_spec')}, this run asks for {load_layout(cfg.env.layout).name!r}"
            f" with {net_spec(cfg).to_dict()}"
        )
    verified_checkpoint(cfg)


def check_fresh_start(cfg: PPOTrainConfig) -> None:
    """A new run does not delete an earlier one's checkpoint without ``overwrite=true``."""
    run_dir = Path(cfg.run_dir)
    found = [run_dir / n for n in (CHECKPOINT_DIR, _CHECKPOINT_OLD, PROGRESS_FILE) if (run_dir / n).exists()]
    if found and not cfg.overwrite:
        raise TrainingError(
            f"run_dir {run_dir} already holds a training run ({found[0]}): resume=true continues it,"
            " overwrite=true deletes it and starts over, or give another run_dir"
        )


def file_sha256(path: Path) -> str:
    """The sha256 of a file, read in 1 MB chunks."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def checkpoint_hashes(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file in a checkpoint folder."""
    return {str(p.relative_to(folder)): file_sha256(p) for p in sorted(folder.rglob("*")) if p.is_file() or p.is_symlink()}


def checkpoint_digest(hashes: dict[str, str]) -> str:
    """One sha256 over a checkpoint's file hashes (what the MLflow run records)."""
    return hashlib.sha256(json.dumps(sorted(hashes.items())).encode()).hexdigest()


def _first_difference(expected: dict[str, str], actual: dict[str, str]) -> str:
    for name in sorted(set(expected) | set(actual)):
        if name not in actual:
            return f"{name} is missing"
        if name not in expected:
            return f"{name} was not part of it"
        if expected[name] != actual[name]:
            return f"{name} has sha256 {actual[name][:16]}..., not the {expected[name][:16]}... recorded"
    return "it differs"


def verified_checkpoint(cfg: PPOTrainConfig) -> Path:
    """The checkpoint folder of ``run_dir`` whose files match the hashes recorded when it was written.

    The hashes are in ``progress.json``; their digest must also be one the run's MLflow record
    vouches for, so a checkpoint and a progress file swapped in together are refused too.

    Raises:
        TrainingError: naming the file that differs, or what is missing, and why bnash refuses.
    """
    run_dir = Path(cfg.run_dir)
    progress = run_dir / PROGRESS_FILE
    saved = json.loads(progress.read_text())
    record = saved.get("checkpoint")
    why = "restoring a checkpoint unpickles its files, and a pickle can run any code"
    if not isinstance(record, dict) or not isinstance(record.get("files"), dict):
        raise TrainingError(f"{progress} records no hashes of its checkpoint (an older bnash wrote it): {why}, so"
                            " bnash restores only checkpoints it hashed; overwrite=true starts over")
    hashes: dict[str, str] = record["files"]
    digest = checkpoint_digest(hashes)
    run_id = saved.get("mlflow_run_id")
    try:
        tracking.configure(cfg.tracking.root)
        vouched = tracking.get_run(run_id).data.tags.get(CHECKPOINT_TAG, "").split()
    except Exception as err:  # MLflow raises its own types for an unknown run
        raise TrainingError(f"the MLflow run {run_id} of {progress} is not in the tracking store {cfg.tracking.root}"
                            f" ({type(err).__name__}), which holds the checkpoint's hash: {why}, so bnash refuses to"
                            " restore it; resume with the tracking.root the run used") from err
    if digest != record.get("sha256") or digest not in vouched:
        raise TrainingError(f"the checkpoint hashes in {progress} are not the ones MLflow run {run_id} recorded when"
                            f" the checkpoint was written: {why}, so bnash refuses to restore it")
    for folder in (run_dir / CHECKPOINT_DIR, run_dir / _CHECKPOINT_OLD):  # the old one if a swap was cut short
        if folder.is_dir() and checkpoint_hashes(folder) == hashes:
            return folder
    live = run_dir / CHECKPOINT_DIR
    if not live.is_dir():
        raise TrainingError(f"resume=true but the checkpoint folder {live} is missing")
    raise TrainingError(f"checkpoint {live} is not the one bnash wrote: {_first_difference(hashes, checkpoint_hashes(live))}."
                        f" It was changed or damaged after it was written; {why}, so bnash refuses to restore it."
                        " overwrite=true starts over")


def write_checkpoint(algo: Any, cfg: PPOTrainConfig, progress: Progress) -> Progress:
    """Write a checkpoint of ``algo``, hash it, and commit it with ``progress``; returns ``progress``
    with the new checkpoint's digest.

    ``progress.checkpoint_sha256`` is the digest of the checkpoint it replaces. At every point a
    SIGKILL may strike, ``progress.json`` names a whole checkpoint, ``checkpoint/`` or
    ``checkpoint.old/``, whose digest the MLflow run vouches for.
    """
    run_dir = Path(cfg.run_dir)
    new, live, old = run_dir / _CHECKPOINT_NEW, run_dir / CHECKPOINT_DIR, run_dir / _CHECKPOINT_OLD
    shutil.rmtree(new, ignore_errors=True)
    algo.save_to_path(str(new.resolve()))
    hashes = checkpoint_hashes(new)
    digest = checkpoint_digest(hashes)
    assert progress.mlflow_run_id is not None
    # The tag before progress.json names the checkpoint.
    tracking.set_tag(progress.mlflow_run_id, CHECKPOINT_TAG, f"{digest} {progress.checkpoint_sha256}".strip())
    shutil.rmtree(old, ignore_errors=True)
    if live.exists():
        live.rename(old)
    new.rename(live)
    record = {
        "iteration": progress.iteration,
        "env_steps": progress.env_steps,
        "mlflow_run_id": progress.mlflow_run_id,
        "elapsed_s": progress.elapsed_s,
        "history": progress.history,
        "net_spec": net_spec(cfg).to_dict(),
        "layout": load_layout(cfg.env.layout).name,
        "runner": str(cfg.train.runner),
        "checkpoint": {"sha256": digest, "files": hashes},
    }
    write_text_whole(run_dir / PROGRESS_FILE, json.dumps(record))
    shutil.rmtree(old, ignore_errors=True)
    return Progress(progress.iteration, progress.env_steps, progress.elapsed_s, progress.history,
                    progress.mlflow_run_id, digest)
