"""Files written whole: a reader never sees half of one, and a crash never leaves half of one behind.

One helper for every file bnash replaces in place (policy files, the human-data cache and its
manifest, a training run's progress record, the play split's games): the content goes to a
temporary name in the same folder, then :func:`os.replace` renames it over the target, which POSIX
makes atomic. Standard library only.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any


def write_whole(path: str | Path, write: Callable[[IO[bytes]], Any], mode: int = 0o666) -> Path:
    """Write ``path`` through ``write(file)`` under a temporary name beside it, then rename it into place.

    ``mode`` is the new file's permissions (less the umask) from its first byte on: 0o600 keeps a
    secret unreadable by others even while it is being written.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.unlink(missing_ok=True)  # a crashed writer's temporary: O_EXCL below makes the mode apply
        with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode), "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_whole(path: str | Path, text: str, mode: int = 0o666) -> Path:
    """:func:`write_whole` of ``text`` as UTF-8."""
    return write_whole(path, lambda f: f.write(text.encode()), mode)
