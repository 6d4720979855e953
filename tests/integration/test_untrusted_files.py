"""No code from files bnash reads: crafted pickles (in a folder, in an archive, served by a package
index) are refused before anything is unpickled; a marker file proves that nothing ran."""

from __future__ import annotations

import hashlib
import io
import pickle
import tarfile
from pathlib import Path

import pytest

from bnash.cli import main
from bnash.data import fetch
from bnash.data.trials import HumanDataError, cache_dir

MEMBERS = "overcooked_ai-1.1.0/src/overcooked_ai_py/data/human_data/"


class _Marker:
    """Unpickling this creates ``path``: the proof that code in a pickle ran."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _crafted_folder(folder: Path, marker: Path) -> Path:
    folder.mkdir()
    for name in fetch.TRIAL_FILES.values():
        (folder / name).write_bytes(pickle.dumps(_Marker(marker)))
    return folder


def _crafted_sdist(path: Path, marker: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(path, "w:gz") as archive:
        for name in fetch.TRIAL_FILES.values():
            data = pickle.dumps(_Marker(marker))
            info = tarfile.TarInfo(MEMBERS + name)
            info.size = len(data)
            archive.addfile(info, io.BytesIO(data))
    return path


def _fetch(source: Path, data_dir: Path, *extra: str) -> str:
    with pytest.raises(SystemExit) as err:
        main(["data", "fetch", f"source_path={source}", f"data_dir={data_dir}", *extra])
    return str(err.value)


@pytest.mark.parametrize("kind", ["folder", "sdist"])
def test_a_crafted_source_is_refused_and_nothing_runs(tmp_path: Path, kind: str) -> None:
    marker = tmp_path / "pwned"
    source = (_crafted_folder(tmp_path / "pickles", marker) if kind == "folder"
              else _crafted_sdist(tmp_path / fetch.SDIST_NAME, marker))
    message = _fetch(source, tmp_path / "data")
    assert "not the pinned" in message and "nothing was unpickled" in message and "trust_source=true" in message
    assert "\n" not in message
    assert not marker.exists() and not cache_dir(tmp_path / "data").exists()
    # The opt-in does what it says: the file is unpickled, and the code in it runs.
    message = _fetch(source, tmp_path / "data", "trust_source=true")
    assert marker.exists() and "lack columns" in message


def _index(root: Path, listing: str) -> str:
    """A file:// package index (PEP 503) whose overcooked-ai page is ``listing``."""
    page = root / "simple" / fetch.SDIST_PROJECT
    page.mkdir(parents=True)
    (page / "index.html").write_text(f"<!DOCTYPE html><html><body>{listing}</body></html>")
    return (root / "simple").as_uri()


def test_the_sdist_comes_from_the_index_as_a_file_and_its_hash_is_checked(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    crafted = _crafted_sdist(tmp_path / "files" / fetch.SDIST_NAME, marker)
    served = _index(tmp_path / "served", f'<a href="{crafted.as_uri()}">{fetch.SDIST_NAME}</a>')
    with pytest.raises(HumanDataError, match=r"served a overcooked_ai-1\.1\.0\.tar\.gz with sha256 \w+, not the pinned"):
        fetch.download_sdist(tmp_path, sources=[served])
    real_hash = hashlib.sha256(crafted.read_bytes()).hexdigest()
    listed = _index(tmp_path / "listed", f'<a href="{crafted.as_uri()}#sha256={real_hash}">{fetch.SDIST_NAME}</a>')
    with pytest.raises(HumanDataError, match="refused before downloading it"):
        fetch.download_sdist(tmp_path, sources=[listed])
    empty = _index(tmp_path / "empty", "")
    with pytest.raises(HumanDataError, match=r"no package index pip is configured with has .*source_path="):
        fetch.download_sdist(tmp_path, sources=[empty])
    # A find-links folder holding the file is a source too, and the same check applies.
    with pytest.raises(HumanDataError, match="not the pinned"):
        fetch.download_sdist(tmp_path, sources=[empty, str(crafted.parent)])
    assert not marker.exists()


def test_pip_s_configured_sources_in_pip_s_order() -> None:
    settings = {"index-url": "https://mirror/simple", "extra-index-url": "file:///a/simple file:///b/simple",
                "find-links": "/opt/wheels"}
    assert fetch.pip_sources(settings) == ["https://mirror/simple", "file:///a/simple", "file:///b/simple", "/opt/wheels"]
    assert fetch.pip_sources({}) == ["https://pypi.org/simple"]
    assert fetch.pip_sources({**settings, "no-index": "true"}) == ["/opt/wheels"]
