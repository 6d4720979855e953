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


def write_whole(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` through ``write(file)`` under a temporary name beside it, then rename it into place."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_whole(path: str | Path, text: str) -> Path:
    """:func:`write_whole` of ``text`` as UTF-8."""
    return write_whole(path, lambda f: f.write(text.encode()))
