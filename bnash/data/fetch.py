"""Obtaining the 2019 human-human trials: download, verify, extract, convert to the bnash cache.

The trials ship inside the public source distribution of ``overcooked-ai==1.1.0`` as two pandas
DataFrame pickles. Unpickling a file can run any code in it, so bnash unpickles only files whose
sha256 is pinned here:

- the sdist is downloaded as a file from the package index pip is configured with
  (``pip config list``: ``index-url``, else PyPI, then ``extra-index-url`` and ``find-links``),
  with no build step: ``pip download`` would run the sdist's build backend to read its metadata;
- its sha256 and those of the two pickles inside are checked before anything is unpickled;
- a user-supplied source (``source_path``: an sdist, or a folder with the two pickles) must hold the
  same pickles. ``trust_source=true`` unpickles other files anyway, and says what that risks.

The pickles are read from memory and converted at once, so no pickle is kept: the cache is
``.npz`` files (read with ``allow_pickle=False``) and a JSON manifest.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import ssl
import subprocess
import sys
import tarfile
import tempfile
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bnash.data.trials import SPLITS, HumanDataError, Trials, parse_trials, save_trials
from bnash.env.layouts import HUMAN_DATA_NAMES, STUDY_LAYOUTS, LayoutError, load_layout

SDIST_PROJECT = "overcooked-ai"
SDIST_REQUIREMENT = f"{SDIST_PROJECT}==1.1.0"
SDIST_NAME = "overcooked_ai-1.1.0.tar.gz"
# sha256 of the files bnash unpickles, pinned from PyPI's listing of overcooked-ai 1.1.0
# (uploaded 2021-05-29) and from the members of that archive.
SDIST_SHA256 = "478bf319274bdb6c5bede8048ee901d088912353111ab85e9fb2bf389c6ccddf"
TRIAL_FILES = {split: f"clean_{split}_trials.pickle" for split in SPLITS}
TRIAL_SHA256 = {
    "train": "28659cfd09ee033d82b56bed905b239f078877e1b09d1f1b916e4bc0480ca4fa",
    "test": "59979552a053f1efe762de976f37dd83e269d70d19b67613c61e856c86705666",
}
_MEMBER_DIR = "src/overcooked_ai_py/data/human_data/"
_MAX_SDIST_BYTES = 16 << 20  # the sdist is 2.3 MB: anything much larger is not it
_MAX_TRIAL_BYTES = 64 << 20  # each pickle is about 27 MB
_DEFAULT_INDEX = "https://pypi.org/simple"
_TIMEOUT_S = 60.0
_RISK = ("unpickling a file can run any code in it. If you trust this file, trust_source=true unpickles it"
         " anyway: any code it holds then runs with your permissions")


def check_layouts(layouts: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The canonical names of ``layouts``, each a layout with human data.

    Raises:
        HumanDataError: for an unknown layout or one without human data, listing those with data.
    """
    names = []
    for name in layouts:
        try:
            layout = load_layout(name)
        except LayoutError as err:
            raise HumanDataError(f"{err}; layouts with human data: {', '.join(STUDY_LAYOUTS)}") from err
        if layout.name not in HUMAN_DATA_NAMES:
            raise HumanDataError(f"layout {layout.name!r} has no human data; layouts with data: {', '.join(STUDY_LAYOUTS)}")
        names.append(layout.name)
    if not names:
        raise HumanDataError(f"layouts is empty; layouts with human data: {', '.join(STUDY_LAYOUTS)}")
    return tuple(dict.fromkeys(names))


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# --- where pip looks: its configured index, extra indexes and find-links ---


def pip_settings() -> dict[str, str]:
    """pip's settings for ``pip download`` here, by name (``index-url``, ...), as ``pip config list``
    reports them: environment variables over the ``download`` section over ``global``."""
    try:
        out = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True,
                             timeout=_TIMEOUT_S, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    ranked: dict[str, tuple[int, str]] = {}
    rank = {"global": 0, "download": 1, ":env:": 2}
    for line in out.splitlines():
        match = re.fullmatch(r"(?P<section>[^.]+)\.(?P<key>[\w-]+)='(?P<value>.*)'", line.strip())
        if match is None or match["section"] not in rank:
            continue
        r = rank[match["section"]]
        if match["key"] not in ranked or ranked[match["key"]][0] <= r:
            ranked[match["key"]] = (r, match["value"])
    return {key: value for key, (_, value) in ranked.items()}


def pip_sources(settings: dict[str, str] | None = None) -> list[str]:
    """The package indexes and find-links locations pip uses here, in pip's order."""
    settings = pip_settings() if settings is None else settings
    sources = []
    if settings.get("no-index", "").lower() not in ("1", "true", "yes", "on"):
        sources.append(settings.get("index-url", _DEFAULT_INDEX))
        sources += settings.get("extra-index-url", "").split()
    sources += settings.get("find-links", "").split()
    return sources


def _as_url(location: str) -> str:
    return location if re.match(r"^[a-z][a-z0-9+.-]*://", location) else Path(location).resolve().as_uri()


def _open(url: str, context: ssl.SSLContext | None, accept: str = "*/*") -> Any:
    if url.startswith("file:"):
        path = Path(urllib.request.url2pathname(urllib.parse.urlparse(url).path))
        if path.is_dir():  # a file:// index or find-links folder
            index = path / "index.html"
            return (index.open("rb"), "text/html") if index.is_file() else (None, "dir")
        return path.open("rb"), ""
    request = urllib.request.Request(url, headers={"Accept": accept, "User-Agent": "bnash-data-fetch"})
    response = urllib.request.urlopen(request, timeout=_TIMEOUT_S, context=context)
    return response, response.headers.get("Content-Type", "")


def _links(page: bytes, content_type: str, base: str) -> dict[str, tuple[str, str | None]]:
    """``{filename: (url, sha256 or None)}`` from a simple-API page (PEP 691 JSON or PEP 503 HTML)."""
    found: dict[str, tuple[str, str | None]] = {}
    if "json" in content_type:
        for f in json.loads(page).get("files", []):
            found[f["filename"]] = (urllib.parse.urljoin(base, f["url"]), (f.get("hashes") or {}).get("sha256"))
        return found
    for href in re.findall(r"""<a\s[^>]*href\s*=\s*["']([^"']+)["']""", page.decode("utf-8", "replace"), re.I):
        url = urllib.parse.urljoin(base, href.replace("&amp;", "&"))
        path, _, fragment = url.partition("#")
        name = urllib.parse.unquote(path.rsplit("/", 1)[-1])
        sha = fragment[len("sha256="):] if fragment.startswith("sha256=") else None
        found[name] = (path, sha)
    return found


def _locate(source: str, context: ssl.SSLContext | None) -> tuple[str, str | None] | None:
    """The URL (and listed sha256) of the sdist at one pip source, or None if it has none."""
    base = _as_url(source)
    if not base.endswith("/"):
        base += "/"
    candidates = [base + f"{SDIST_PROJECT}/", base]  # an index's project page; a find-links page or folder
    for page_url in candidates:
        try:
            handle, content_type = _open(page_url, context, "application/vnd.pypi.simple.v1+json, text/html;q=0.1")
        except (urllib.error.URLError, OSError, ValueError):
            continue
        if content_type == "dir":  # a find-links folder without index.html: the file itself, if there
            path = Path(urllib.request.url2pathname(urllib.parse.urlparse(page_url).path)) / SDIST_NAME
            if path.is_file():
                return path.as_uri(), None
            continue
        with handle:
            links = _links(handle.read(4 << 20), content_type, page_url)
        if SDIST_NAME in links:
            return links[SDIST_NAME]
    return None


def download_sdist(dest_dir: Path, sources: list[str] | None = None, progress: Callable[[str], None] = print) -> Path:
    """Download ``overcooked_ai-1.1.0.tar.gz`` from the first pip source that has it and check its
    sha256 against the pin; returns its path. No pip command runs, so no build backend runs either.

    Raises:
        HumanDataError: if no source has the file, or a source serves another file under its name.
    """
    settings = pip_settings() if sources is None else {}
    sources = pip_sources(settings) if sources is None else sources
    context = ssl.create_default_context(cafile=settings["cert"]) if settings.get("cert") else None
    tried = []
    for source in sources:
        found = _locate(source, context)
        if found is None:
            tried.append(f"{source}: no {SDIST_NAME}")
            continue
        url, listed = found
        if listed is not None and listed != SDIST_SHA256:
            raise HumanDataError(f"{source} lists {SDIST_NAME} with sha256 {listed}, not the pinned {SDIST_SHA256}:"
                                 " refused before downloading it")
        progress(f"downloading {url}")
        try:
            handle, _ = _open(url, context)
            with handle:
                data = handle.read(_MAX_SDIST_BYTES + 1)
        except (urllib.error.URLError, OSError, ValueError) as err:
            tried.append(f"{url}: {err}")
            continue
        digest = _sha256(data)
        if len(data) > _MAX_SDIST_BYTES or digest != SDIST_SHA256:
            raise HumanDataError(f"{url} served a {SDIST_NAME} with sha256 {digest}, not the pinned {SDIST_SHA256}:"
                                 " refused; nothing was unpickled")
        path = dest_dir / SDIST_NAME
        path.write_bytes(data)
        return path
    raise HumanDataError(
        f"no package index pip is configured with has {SDIST_NAME} ({'; '.join(tried) or 'no index configured'})."
        f" Get it by hand from https://pypi.org/project/{SDIST_PROJECT}/1.1.0/#files (sha256 {SDIST_SHA256})"
        f" and run `bnash data fetch source_path=/path/to/{SDIST_NAME}`; source_path may also be a folder"
        f" holding {' and '.join(TRIAL_FILES.values())}."
    )


# --- reading the two pickles, verified ---


def _unpickle(data: bytes, split: str, where: str, progress: Callable[[str], None]) -> Any:
    import pandas as pd

    if _sha256(data) != TRIAL_SHA256[split]:
        progress(f"warning: unpickling {where}, whose sha256 is not the pinned one, because trust_source=true")
    try:
        return pd.read_pickle(io.BytesIO(data))
    except Exception as err:  # pandas raises many types on a damaged pickle
        raise HumanDataError(f"cannot read the trials from {where}: {type(err).__name__}: {err}") from err


def _pickles_from_sdist(path: Path) -> dict[str, tuple[bytes, str]]:
    found: dict[str, tuple[bytes, str]] = {}
    try:
        with tarfile.open(path, "r:gz") as archive:
            members = {Path(m.name).name: m for m in archive.getmembers() if m.name.endswith(".pickle")}
            for split, filename in TRIAL_FILES.items():
                member = members.get(filename)
                if member is None or _MEMBER_DIR not in member.name:
                    raise HumanDataError(f"{path} holds no {_MEMBER_DIR}{filename}; is it {SDIST_NAME}?")
                if not member.isfile() or member.size > _MAX_TRIAL_BYTES:
                    raise HumanDataError(f"{path}: {member.name} is not a regular file of at most {_MAX_TRIAL_BYTES} bytes")
                extracted = archive.extractfile(member)
                assert extracted is not None  # a regular file
                found[split] = (extracted.read(), f"{path}:{member.name}")
    except (tarfile.TarError, EOFError, OSError) as err:
        raise HumanDataError(f"corrupt archive {path}: {err}; download {SDIST_NAME} again") from err
    return found


def _pickles_from_folder(folder: Path) -> dict[str, tuple[bytes, str]]:
    found = {}
    for split, filename in TRIAL_FILES.items():
        file = folder / filename
        if not file.is_file():
            raise HumanDataError(f"{folder} holds no {filename}")
        if file.stat().st_size > _MAX_TRIAL_BYTES:
            raise HumanDataError(f"{file} is larger than {_MAX_TRIAL_BYTES} bytes: it is not the 2019 trials")
        found[split] = (file.read_bytes(), str(file))
    return found


def read_frames(source: Path, trust_source: bool = False, progress: Callable[[str], None] = print) -> dict[str, Any]:
    """The train and test DataFrames from an sdist archive or a folder with the two pickles, each
    unpickled only if its sha256 is the pinned one (or ``trust_source``).

    Raises:
        HumanDataError: for a missing or corrupt source, a file whose hash differs (naming it, both
            hashes and the risk), or trials that lack the expected columns.
    """
    if not source.exists():
        raise HumanDataError(f"source_path {str(source)!r} does not exist; give {SDIST_NAME} or a folder with the pickles")
    pickles = _pickles_from_folder(source) if source.is_dir() else _pickles_from_sdist(source)
    if not trust_source:  # every file is checked before the first one is unpickled
        for split, (data, where) in pickles.items():
            if _sha256(data) != TRIAL_SHA256[split]:
                raise HumanDataError(f"{where} has sha256 {_sha256(data)}, not the pinned {TRIAL_SHA256[split]} of the"
                                     f" 2019 {split} trials: refused, nothing was unpickled, because {_RISK}")
    frames = {split: _unpickle(data, split, where, progress) for split, (data, where) in pickles.items()}
    for split, frame in frames.items():
        missing = {"state", "joint_action", "next_state", "layout_name", "reward_norm"} - set(getattr(frame, "columns", []))
        if missing:
            raise HumanDataError(f"the {split} trials from {source} lack columns {sorted(missing)}; is the file corrupt?")
    return frames


def fetch_human_data(
    data_dir: str | Path,
    source_path: str | Path | None = None,
    layouts: tuple[str, ...] | list[str] = STUDY_LAYOUTS,
    progress: Callable[[str], None] = print,
    trust_source: bool = False,
) -> Path:
    """Obtain the trials and write the bnash cache under ``data_dir``; returns the manifest path.

    The layouts asked for are added to the cache (or replace their own entries); other layouts
    already in it stay.
    """
    names = check_layouts(layouts)  # before any download
    target = next(p for p in (Path(data_dir).resolve(), *Path(data_dir).resolve().parents) if p.exists())
    if not target.is_dir():
        raise HumanDataError(f"data_dir {str(data_dir)!r} cannot hold the cache: {target} is a file, not a folder")
    if source_path is not None and not Path(source_path).exists():
        raise HumanDataError(f"source_path {str(source_path)!r} does not exist; give {SDIST_NAME} or a folder with the pickles")
    with tempfile.TemporaryDirectory(prefix="bnash-fetch-") as tmp:
        if source_path is None:
            progress(f"downloading {SDIST_REQUIREMENT} (the source distribution file; nothing is built or installed) ...")
            source = download_sdist(Path(tmp), progress=progress)
        else:
            source = Path(source_path)
        frames = read_frames(source, trust_source, progress)
        source_info: dict[str, Any] = {"requirement": SDIST_REQUIREMENT, "path": source.name, "trusted": trust_source}
        if source.is_file():
            source_info["sha256"] = hashlib.sha256(source.read_bytes()).hexdigest()
        trials: list[Trials] = []
        for split in SPLITS:
            for name in names:
                t = parse_trials(frames[split], name, split)
                progress(f"parsed {name:>22} {split:>5}: {t.num_transitions:>6} transitions, {t.num_games} games")
                trials.append(t)
    return save_trials(data_dir, trials, source_info)
