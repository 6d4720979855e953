"""Checkpoints that outlive their node: each one signed and sent to the run's artifacts on the
tracking server, and fetched from there by a re-run of the job on another node.

A sweep's training job whose node dies is re-run elsewhere by the bnash Ray launcher, where its
``run_dir`` does not exist. With a tracking server and the sweep's checkpoint key
(``BNASH_CHECKPOINT_KEY``, which the launcher makes per sweep and hands every job in its task
arguments, never in a listing), every checkpoint the job commits also goes to its MLflow run, in
``resume/``:

- the checkpoint folder as one archive, in one of two slots (``checkpoint_a.tar.gz``,
  ``checkpoint_b.tar.gz``): never the one the manifest names, so a node that dies mid-upload
  leaves the last whole one in place;
- then ``manifest.json``: the run's progress record (``progress.json``, with every file's sha256),
  the archive's name and sha256, and an HMAC-SHA256 over the three with the key.

Restoring a checkpoint unpickles it, and the tracking server is the network: a re-run restores
one only if the HMAC matches, which no one without the key (the server included) can make, the
archive's sha256 matches the manifest, and, after the archive is unpacked (tar's ``data`` filter:
no links, no paths out of the folder), every file matches the hashes and the MLflow run vouches for
them, as ``resume=true`` checks them on one machine. A driver started again makes a new key: the
checkpoints of the old one are then refused, and the job starts over.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import shutil
import tarfile
import tempfile
from pathlib import Path
from typing import Any

from bnash import tracking
from bnash.config import PPOTrainConfig
from bnash.runtime.shipping import CHECKPOINT_KEY_ENV
from bnash.train.ppo.checkpoint import CHECKPOINT_DIR, PROGRESS_FILE, clear_checkpoints, file_sha256
from bnash.train.ppo.errors import TrainingError

RESUME_ARTIFACT_DIR = "resume"
MANIFEST = "manifest.json"
SLOTS = ("checkpoint_a.tar.gz", "checkpoint_b.tar.gz")


def checkpoint_key() -> bytes | None:
    """This process's checkpoint key (``BNASH_CHECKPOINT_KEY``, hex), or None.

    Raises:
        TrainingError: the variable is set but is not hex.
    """
    value = os.environ.get(CHECKPOINT_KEY_ENV, "")
    if not value:
        return None
    try:
        return bytes.fromhex(value)
    except ValueError:
        raise TrainingError(f"{CHECKPOINT_KEY_ENV} is not a hex string (its value is not shown)") from None


def signature(key: bytes, body: dict[str, Any]) -> str:
    """The HMAC-SHA256 of a manifest's body (its fields but the signature), with ``key``."""
    return hmac.new(key, json.dumps(body, sort_keys=True).encode(), hashlib.sha256).hexdigest()


class SharedCheckpoints:
    """Sends each checkpoint a run commits to its MLflow artifacts, signed (the module docstring).

    Args:
        run_id: the training run.
        key: the sweep's checkpoint key.
        named: the archive the run's manifest names now (None: none yet), which is never overwritten.
    """

    def __init__(self, run_id: str, key: bytes, named: str | None = None) -> None:
        self.run_id, self.key, self.named = run_id, key, named

    @classmethod
    def for_run(cls, cfg: PPOTrainConfig, run_id: str, resumed: bool) -> SharedCheckpoints | None:
        """For a run that logs to a tracking server with a checkpoint key; else None (a folder store
        is on this machine, and a run without a key has no way to sign)."""
        key = checkpoint_key()
        if key is None or not tracking.is_server(cfg.tracking.root):
            return None
        named = None
        if resumed:
            with tempfile.TemporaryDirectory() as folder:
                found = tracking.download_artifact(run_id, f"{RESUME_ARTIFACT_DIR}/{MANIFEST}", folder)
                named = json.loads(found.read_text()).get("archive") if found else None
        return cls(run_id, key, named)

    def __call__(self, run_dir: Path) -> None:
        """Send ``run_dir``'s committed checkpoint and its progress record, archive first."""
        archive_name = SLOTS[1] if self.named == SLOTS[0] else SLOTS[0]
        with tempfile.TemporaryDirectory() as folder:
            archive = Path(folder) / archive_name
            with tarfile.open(archive, "w:gz") as tar:
                tar.add(run_dir / CHECKPOINT_DIR, arcname=CHECKPOINT_DIR)
            body = {"progress": json.loads((run_dir / PROGRESS_FILE).read_text()), "archive": archive_name,
                    "archive_sha256": file_sha256(archive)}
            manifest = Path(folder) / MANIFEST
            manifest.write_text(json.dumps(body | {"signature": signature(self.key, body)}))
            tracking.log_artifact(self.run_id, archive, RESUME_ARTIFACT_DIR)
            tracking.log_artifact(self.run_id, manifest, RESUME_ARTIFACT_DIR)
        self.named = archive_name


def fetch_checkpoint(cfg: PPOTrainConfig, run_id: str) -> bool:
    """Put run ``run_id``'s last shared checkpoint into ``cfg.run_dir`` (its progress file and
    checkpoint folder), ready for ``resume=true``; False if the run shared none, or there is no key
    or server to fetch it with.

    Raises:
        TrainingError: the manifest is not signed with this sweep's key, or names another run, or
            the archive is not the one it names. Nothing is unpacked then.
    """
    key = checkpoint_key()
    if key is None or not tracking.is_server(cfg.tracking.root):
        return False
    why = "restoring a checkpoint unpickles its files, and a pickle can run any code"
    with tempfile.TemporaryDirectory() as folder:
        found = tracking.download_artifact(run_id, f"{RESUME_ARTIFACT_DIR}/{MANIFEST}", folder)
        if found is None:
            return False
        manifest = json.loads(found.read_text())
        body = {k: manifest.get(k) for k in ("progress", "archive", "archive_sha256")}
        if not hmac.compare_digest(str(manifest.get("signature", "")), signature(key, body)):
            raise TrainingError(f"the checkpoint that MLflow run {run_id} shared is not signed with this sweep's"
                                f" checkpoint key ({CHECKPOINT_KEY_ENV}): {why}, so bnash refuses it")
        progress = body["progress"]
        if body["archive"] not in SLOTS or not isinstance(progress, dict) or progress.get("mlflow_run_id") != run_id:
            raise TrainingError(f"the checkpoint manifest of MLflow run {run_id} names another run or archive: {why},"
                                " so bnash refuses it")
        archive = tracking.download_artifact(run_id, f"{RESUME_ARTIFACT_DIR}/{body['archive']}", folder)
        if archive is None or file_sha256(archive) != body["archive_sha256"]:
            raise TrainingError(f"the checkpoint archive of MLflow run {run_id} is missing or not the one its signed"
                                f" manifest names: {why}, so bnash refuses it")
        run_dir = Path(cfg.run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        clear_checkpoints(run_dir)
        staging = Path(tempfile.mkdtemp(prefix=".fetched.", dir=run_dir))
        try:
            with tarfile.open(archive, "r:gz") as tar:
                tar.extractall(staging, filter="data")
            (staging / CHECKPOINT_DIR).rename(run_dir / CHECKPOINT_DIR)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        (run_dir / PROGRESS_FILE).write_text(json.dumps(progress))
    return True
