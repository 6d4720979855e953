"""Which code ran: the project's git commit, written into every run and report so a result names its code.

A cluster job runs a shipped copy of the project without ``.git``; the driver puts its own commit in
``BNASH_GIT_COMMIT`` (:data:`COMMIT_ENV`) for the job to report instead. Standard library only: code
that writes a report without touching MLflow asks here.
"""

from __future__ import annotations

import functools
import os
import subprocess
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[2]  # the git work tree this code was loaded from
COMMIT_ENV = "BNASH_GIT_COMMIT"  # the driver's commit, for jobs whose shipped copy of the code has no .git


def git_commit() -> str:
    """The project's git commit, with ``-dirty`` if the work tree has changes; ``unknown`` outside git.
    A cluster job's code is a copy without ``.git``: it reports the driver's, from ``BNASH_GIT_COMMIT``."""
    if os.environ.get(COMMIT_ENV):
        return os.environ[COMMIT_ENV]
    return _checkout_commit()


@functools.cache  # once a process: a commit made while it runs does not change the code it has loaded
def _checkout_commit() -> str:
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=PROJECT_ROOT, capture_output=True, text=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("-dirty" if dirty else "")
