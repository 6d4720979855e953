"""Files written whole: the old content stays until the new one is complete, and no temporary is left."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from bnash.files import write_text_whole, write_whole


def test_a_file_is_replaced_whole_or_not_at_all(tmp_path: Path) -> None:
    target = tmp_path / "progress.json"
    write_text_whole(target, '{"iteration": 1}')
    assert target.read_text() == '{"iteration": 1}'

    def half_then_crash(f) -> None:
        f.write(b'{"iterat')
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_whole(target, half_then_crash)
    assert target.read_text() == '{"iteration": 1}'  # the old file, untouched
    assert [p.name for p in tmp_path.iterdir()] == ["progress.json"]  # and no temporary left behind
    write_text_whole(target, '{"iteration": 2}')
    assert target.read_text() == '{"iteration": 2}'


def test_a_private_file_is_never_readable_by_others(tmp_path: Path) -> None:
    target = tmp_path / "secret.txt"
    write_text_whole(target, "s3cret", mode=0o600)
    assert stat.S_IMODE(target.stat().st_mode) == 0o600 and target.read_text() == "s3cret"
    (tmp_path / f".secret.txt.{os.getpid()}.tmp").write_text("left by a crash")  # mode 0644
    write_text_whole(target, "again", mode=0o600)
    assert stat.S_IMODE(target.stat().st_mode) == 0o600 and sorted(p.name for p in tmp_path.iterdir()) == ["secret.txt"]
