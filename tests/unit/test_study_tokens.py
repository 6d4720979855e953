"""Participant tokens: only hashes server-side, raw links in a 0600 file, constant-time checks, single
use, and nothing saved replaced silently."""

from __future__ import annotations

import csv
import json
import stat
from pathlib import Path
from typing import Any

import pytest

from bnash.config import PlayerConfig
from bnash.study.schema import EndConfig, PracticeConfig, StudyCommandConfig, StudyConfig
from bnash.study.store import StudyStore
from bnash.study.tokens import (
    TokenError,
    TokenList,
    check_researcher_secret,
    ensure_researcher_secret,
    token_hash,
    tokens_command,
    write_tokens,
)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _links(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _token(link: str) -> str:
    return link.rpartition("token=")[2]


def test_links_hold_the_tokens_and_the_server_only_their_hashes(tmp_path: Path) -> None:
    written = write_tokens(tmp_path, "s", 5, "http://host:1/")
    rows = _links(written.links_path)
    assert [r["number"] for r in rows] == ["1", "2", "3", "4", "5"]
    assert all(r["link"].startswith("http://host:1/study?token=") for r in rows)
    tokens = [_token(r["link"]) for r in rows]
    assert len(set(tokens)) == 5 and all(len(t) == 43 for t in tokens)
    assert _mode(written.links_path) == 0o600 and _mode(written.links_path.parent) == 0o700
    server_side = written.tokens_path.read_text()
    assert not any(t in server_side for t in tokens)  # hashes only
    listed = TokenList.load(tmp_path)
    assert [e.hash for e in listed.entries] == [token_hash(t) for t in tokens] == [r["token_hash"] for r in rows]
    assert [listed.check(t) for t in tokens] == [token_hash(t) for t in tokens]
    forged = tokens[0][:-1] + ("A" if tokens[0][-1] != "A" else "B")
    for bad in (forged, "", "x" * 10_000, None, 7, tokens[0] + " ", token_hash(tokens[0])):
        assert listed.check(bad) is None


def test_a_token_is_marked_used_once_and_the_mark_is_saved(tmp_path: Path) -> None:
    rows = _links(write_tokens(tmp_path, "s", 2, "http://h").links_path)
    h = token_hash(_token(rows[0]["link"]))
    listed = TokenList.load(tmp_path)
    assert not listed.is_used(h)
    listed.mark_used(h, unix_s=0)
    listed.mark_used(h, unix_s=99)  # the first time stands
    again = TokenList.load(tmp_path)
    assert again.is_used(h) and not again.is_used(rows[1]["token_hash"])
    assert [e.used_utc for e in again.entries] == ["1970-01-01T00:00:00Z", None]
    with pytest.raises(TokenError, match="not in the list"):
        again.mark_used("0" * 64)


def test_an_existing_list_is_kept_unless_appended_to_or_overwritten(tmp_path: Path) -> None:
    first = write_tokens(tmp_path, "s", 3, "http://h")
    before = first.tokens_path.read_text()
    with pytest.raises(TokenError, match="exists \\(3 tokens\\); append=true adds 2 links, overwrite=true") as err:
        write_tokens(tmp_path, "s", 2, "http://h")
    assert "\n" not in str(err.value) and first.tokens_path.read_text() == before
    more = write_tokens(tmp_path, "s", 2, "http://h", append=True)
    assert more.total == 5 and [r["number"] for r in _links(more.links_path)] == ["1", "2", "3", "4", "5"]
    assert json.loads(before)["tokens"] == json.loads(more.tokens_path.read_text())["tokens"][:3]
    with pytest.raises(TokenError, match="study 's''s, not 'other''s"):
        write_tokens(tmp_path, "other", 1, "http://h", append=True)
    replaced = write_tokens(tmp_path, "s", 1, "http://h", overwrite=True)
    assert replaced.total == 1 and len(_links(replaced.links_path)) == 1


def test_the_researcher_secret_is_made_once_and_only_its_hash_is_kept(tmp_path: Path) -> None:
    raw_path = ensure_researcher_secret(tmp_path)
    assert raw_path is not None and _mode(raw_path) == 0o600
    secret = raw_path.read_text().strip()
    assert secret not in (tmp_path / "researcher_secret.sha256").read_text()
    assert ensure_researcher_secret(tmp_path) is None and raw_path.read_text().strip() == secret
    assert check_researcher_secret(tmp_path, secret)
    assert not any(check_researcher_secret(tmp_path, bad) for bad in (secret[:-1] + "x", "", None, token_hash(secret)))
    assert not check_researcher_secret(tmp_path / "none", secret)


def _command(tmp_path: Path, **changes: Any) -> StudyCommandConfig:
    study = StudyConfig(name="s", conditions=[PlayerConfig(name="a", policy="stay")], practice=PracticeConfig(rounds=0),
                        end=EndConfig(completion_code="C"))
    return StudyCommandConfig(study=study, study_dir=str(tmp_path), **changes)


def test_the_command_never_prints_a_raw_token_and_guards_live_sessions(tmp_path: Path) -> None:
    lines: list[str] = []
    written = tokens_command(_command(tmp_path, n=3), lines.append)
    tokens = [_token(r["link"]) for r in _links(written.links_path)]
    secret = (tmp_path / "private" / "researcher_secret.txt").read_text().strip()
    assert len(lines) == 2 and not any(t in line for t in [*tokens, secret] for line in lines)
    cfg = _command(tmp_path, n=1, overwrite=True)
    with StudyStore(tmp_path, cfg.study) as store:
        store.start_session(token_hash(tokens[0]))
    with pytest.raises(TokenError, match=r"has 1 sessions .* use append=true"):
        tokens_command(cfg, lines.append)
    assert TokenList.load(tmp_path).check(tokens[0]) is not None  # untouched
