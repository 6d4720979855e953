"""Participant tokens and the researcher's secret: ``bnash study tokens study=<name> n=40``.

A token is ``secrets.token_urlsafe(32)``: 32 random bytes, 43 URL-safe characters, which cannot be
guessed. The server keeps only its SHA-256 (hex), in ``<study_dir>/tokens.json``. The raw tokens are
written once, in the participants' links, to ``<study_dir>/private/links.csv`` (mode 0600, in a
folder of mode 0700), for the researcher to hand out; the server never reads that folder. The
researcher's secret is made the same way, raw in ``private/researcher_secret.txt`` (0600), its hash
in ``researcher_secret.sha256``. Nothing here logs or prints a raw token.

A presented token is checked by :meth:`TokenList.check`: anything that is not of a token's form is
refused unhashed, the rest is hashed and compared with every stored hash by
:func:`hmac.compare_digest`, all of them, so the time taken does not depend on which hash matched.

Single use: a token starts one session. The server starts the session in the store first
(:meth:`bnash.study.store.StudyStore.start_session`), then calls :meth:`TokenList.mark_used`; the
same token presented again resumes that session (``StudyStore.session(hash)``) and never starts
another. A crash between the two leaves a session whose token is not yet marked: the store is the
record of sessions, and the mark follows it.

Nothing saved is replaced silently: an existing token list stays unless ``overwrite=true`` (refused
while the study has sessions, whose tokens it would lock out) or ``append=true`` (n more links).
"""

from __future__ import annotations

import csv
import hashlib
import hmac
import io
import json
import os
import re
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from bnash.files import write_text_whole
from bnash.study.schema import StudyCommandConfig

TOKEN_BYTES: Final = 32  # secrets.token_urlsafe(32): 256 random bits
TOKEN_PATTERN: Final = re.compile(r"^[A-Za-z0-9_-]{43}$")  # the form token_urlsafe(32) has; others are refused unhashed
TOKENS_FORMAT: Final = "bnash-study-tokens"
TOKENS_VERSION: Final = 1
TOKENS_FILE: Final = "tokens.json"  # hashes and times only
SECRET_HASH_FILE: Final = "researcher_secret.sha256"
PRIVATE_DIR: Final = "private"  # the researcher's: raw tokens and the raw secret (0700 folder, 0600 files)
LINKS_FILE: Final = "links.csv"
SECRET_FILE: Final = "researcher_secret.txt"
LINK_PATH: Final = "/study"  # a participant's link: <base_url>/study?token=<token>
LINK_COLUMNS: Final = ("number", "link", "token_hash")
PRIVATE_FILE_MODE: Final = 0o600
PRIVATE_DIR_MODE: Final = 0o700


class TokenError(ValueError):
    """A token list that is missing, corrupt, or would be replaced."""


def new_token() -> str:
    """A fresh random token (43 URL-safe characters)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def token_hash(token: str) -> str:
    """The SHA-256 of ``token`` (UTF-8), in hex: what the server stores and the data carries."""
    return hashlib.sha256(token.encode()).hexdigest()


def participant_link(base_url: str, token: str) -> str:
    """The link a participant opens: ``<base_url>/study?token=<token>``."""
    return f"{base_url.rstrip('/')}{LINK_PATH}?token={token}"


def _utc(unix_s: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(unix_s))


def private_dir(study_dir: str | Path) -> Path:
    """The researcher's folder of the study, created with mode 0700."""
    path = Path(study_dir) / PRIVATE_DIR
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, PRIVATE_DIR_MODE)  # mkdir's mode is masked by the umask, and an existing folder keeps its own
    return path


@dataclass(frozen=True)
class TokenEntry:
    """One token as the server knows it."""

    hash: str  # token_hash of the raw token
    created_utc: str
    used_utc: str | None = None  # when its session started; None: not used yet


class TokenList:
    """The study's token hashes (``tokens.json``): check a presented token, mark one used.

    Load it with :meth:`load`. Not thread-safe: one writer (the server's event loop).
    """

    def __init__(self, path: Path, study: str, entries: list[TokenEntry]) -> None:
        self.path, self.study = path, study
        self._entries = {e.hash: e for e in entries}

    @classmethod
    def load(cls, study_dir: str | Path) -> TokenList:
        """The token list of the study in ``study_dir``.

        Raises:
            TokenError: no list there (run ``bnash study tokens``), or a corrupt one.
        """
        path = Path(study_dir) / TOKENS_FILE
        if not path.is_file():
            raise TokenError(f"no token list at {path}; write one with `bnash study tokens study=<name> n=<count>`")
        try:
            data = json.loads(path.read_text())
            if data.get("format") != TOKENS_FORMAT or data.get("version") != TOKENS_VERSION:
                raise ValueError(f"not a {TOKENS_FORMAT} v{TOKENS_VERSION} file")
            entries = [TokenEntry(**e) for e in data["tokens"]]
        except (ValueError, KeyError, TypeError) as err:
            raise TokenError(f"corrupt token list {path}: {err}") from err
        return cls(path, str(data["study"]), entries)

    @property
    def entries(self) -> list[TokenEntry]:
        return list(self._entries.values())

    def __len__(self) -> int:
        return len(self._entries)

    def check(self, token: object) -> str | None:
        """The hash of ``token`` if it is one of the list's (used or not), else None. Constant time in
        which entry matched: every stored hash is compared with :func:`hmac.compare_digest`."""
        if not isinstance(token, str) or not TOKEN_PATTERN.match(token):
            return None
        presented = token_hash(token)
        found = None
        for stored in self._entries:
            if hmac.compare_digest(stored, presented):
                found = stored
        return found

    def is_used(self, hash_: str) -> bool:
        entry = self._entries.get(hash_)
        return entry is not None and entry.used_utc is not None

    def mark_used(self, hash_: str, unix_s: float | None = None) -> None:
        """Record that the token of ``hash_`` started its session (the file is rewritten whole).

        Raises:
            TokenError: ``hash_`` is not in the list.
        """
        entry = self._entries.get(hash_)
        if entry is None:
            raise TokenError("mark_used: that token hash is not in the list")
        if entry.used_utc is None:
            self._entries[hash_] = TokenEntry(entry.hash, entry.created_utc, _utc(time.time() if unix_s is None else unix_s))
            self._save()

    def _save(self) -> None:
        _write_token_file(self.path, self.study, self.entries)


def _write_token_file(path: Path, study: str, entries: list[TokenEntry]) -> None:
    body = {"format": TOKENS_FORMAT, "version": TOKENS_VERSION, "study": study,
            "tokens": [{"hash": e.hash, "created_utc": e.created_utc, "used_utc": e.used_utc} for e in entries]}
    write_text_whole(path, json.dumps(body, indent=1))


@dataclass(frozen=True)
class TokensWritten:
    """What :func:`write_tokens` wrote."""

    tokens_path: Path  # the hashes (server side)
    links_path: Path  # the links with raw tokens (the researcher's, mode 0600)
    new: int  # links written now
    total: int  # tokens in the list


def write_tokens(study_dir: str | Path, study: str, n: int, base_url: str, *, append: bool = False,
                 overwrite: bool = False) -> TokensWritten:
    """Make ``n`` tokens: their hashes into ``tokens.json``, their links into ``private/links.csv``.

    Raises:
        TokenError: a list exists and neither ``append`` nor ``overwrite`` is set; or it is another study's.
    """
    if n < 1:
        raise TokenError(f"n must be a positive number of links, got {n}")
    study_dir = Path(study_dir)
    study_dir.mkdir(parents=True, exist_ok=True)
    tokens_path, links_path = study_dir / TOKENS_FILE, private_dir(study_dir) / LINKS_FILE
    kept: list[TokenEntry] = []
    old_links: list[dict[str, str]] = []
    if tokens_path.is_file():
        if not (append or overwrite):
            raise TokenError(f"{tokens_path} exists ({len(TokenList.load(study_dir))} tokens); append=true adds"
                             f" {n} links, overwrite=true replaces the list")
        if append:
            existing = TokenList.load(study_dir)
            if existing.study != study:
                raise TokenError(f"{tokens_path} is study {existing.study!r}'s, not {study!r}'s")
            kept = existing.entries
            if links_path.is_file():
                with links_path.open(newline="", encoding="utf-8") as f:
                    old_links = list(csv.DictReader(f))
    now = _utc(time.time())
    raw = [new_token() for _ in range(n)]
    entries = [*kept, *(TokenEntry(token_hash(t), now) for t in raw)]
    rows = [*old_links, *({"number": str(len(kept) + i + 1), "link": participant_link(base_url, t),
                           "token_hash": token_hash(t)} for i, t in enumerate(raw))]
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(LINK_COLUMNS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_whole(links_path, text.getvalue(), mode=PRIVATE_FILE_MODE)  # the raw tokens first: a crash after
    _write_token_file(tokens_path, study, entries)  # this leaves links the server does not know, never the reverse
    return TokensWritten(tokens_path, links_path, n, len(entries))


def ensure_researcher_secret(study_dir: str | Path) -> Path | None:
    """Make the researcher's secret if the study has none: raw into ``private/researcher_secret.txt``
    (0600), its hash into ``researcher_secret.sha256``. Returns the raw file's path if it was made now,
    None if a secret's hash was there already (the raw file may since have moved)."""
    hash_path = Path(study_dir) / SECRET_HASH_FILE
    if hash_path.is_file():
        return None
    secret = new_token()
    raw_path = write_text_whole(private_dir(study_dir) / SECRET_FILE, secret + "\n", mode=PRIVATE_FILE_MODE)
    write_text_whole(hash_path, token_hash(secret) + "\n")
    return raw_path


def check_researcher_secret(study_dir: str | Path, presented: object) -> bool:
    """Whether ``presented`` is the study's researcher secret (False if the study has none)."""
    hash_path = Path(study_dir) / SECRET_HASH_FILE
    if not isinstance(presented, str) or not TOKEN_PATTERN.match(presented) or not hash_path.is_file():
        return False
    return hmac.compare_digest(hash_path.read_text().strip(), token_hash(presented))


def tokens_command(cfg: StudyCommandConfig, log: Callable[[str], Any] = print) -> TokensWritten:
    """``bnash study tokens``: ``cfg.n`` links (and the researcher's secret if there is none yet).

    Raises:
        TokenError: an existing list without append/overwrite, or overwrite while sessions exist.
    """
    from bnash.study.store import read_store

    study_dir = Path(cfg.study_dir)
    if cfg.overwrite and (sessions := len(read_store(study_dir).sessions)):
        raise TokenError(f"study {cfg.study.name!r} has {sessions} sessions in {study_dir}; replacing its tokens would"
                         " lock them out of their sessions: use append=true to add links")
    written = write_tokens(study_dir, cfg.study.name, cfg.n, cfg.base_url, append=cfg.append, overwrite=cfg.overwrite)
    log(f"bnash study tokens: {written.new} single-use links for study {cfg.study.name!r} in {written.links_path}"
        f" (mode 0600, for you only: hand each link to one participant); {written.total} token hashes in"
        f" {written.tokens_path}")
    if (secret := ensure_researcher_secret(study_dir)) is not None:
        log(f"  the researcher's secret for the progress page is in {secret} (mode 0600); only its hash is kept")
    if cfg.study.open_enrolment:
        log("  note: open_enrolment is true, so anyone who opens the study gets a session, link or not")
    return written
