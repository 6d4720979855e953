"""What the web tests share: Debian's headless Chromium, launched in a thread while a server starts,
a GET that does not follow redirects (to see a 303 and its cookie), and a bounded wait."""

from __future__ import annotations

import asyncio
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
# Debian's Chromium as root, headless, with nothing that reaches out of this machine.
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1100,720")
NOT_INSTALLED = "Debian's chromium and chromium-driver are not installed (.ci/run installs them)"


def launch_chromium(extra_flags: tuple[str, ...] = (), bidi: bool = False) -> Any:
    """A chromedriver session of headless Chromium with a fresh profile (``bidi``: WebDriver BiDi on)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    options.enable_bidi = bidi
    for flag in (*CHROMIUM_FLAGS, *extra_flags, f"--user-data-dir={tempfile.mkdtemp(prefix='bnash-chromium-')}"):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)


def chromium_in_background(extra_flags: tuple[str, ...] = (), bidi: bool = False) -> Iterator[Future[Any] | None]:
    """For a module fixture: Chromium launching in a thread (None if not installed), quit at the end."""
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        yield None
        return
    with ThreadPoolExecutor(1) as pool:
        launched = pool.submit(launch_chromium, extra_flags, bidi)
        yield launched
        if launched.exception() is None:
            launched.result().quit()


def get_no_redirect(url: str, headers: dict[str, str] | None = None, method: str = "GET",
                    body: bytes | None = None) -> tuple[int, dict[str, str], bytes]:
    """The status, headers and body of ``url``, without following a redirect."""

    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *args: object, **kwargs: object) -> None:
            return None

    request = urllib.request.Request(url, headers=headers or {}, method=method, data=body)
    try:
        with urllib.request.build_opener(NoRedirect).open(request, timeout=10) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as err:
        return err.code, dict(err.headers), err.read()


def wait_until(check: Callable[[], Any], timeout_s: float, what: str, poll_s: float = 0.05) -> Any:
    """``check()``'s first truthy value, polled every ``poll_s``; AssertionError naming ``what`` after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def handshake_status(ws_url: str, headers: dict[str, str] | None = None) -> int:
    """The HTTP status a websocket handshake at ``ws_url`` gets: 101 when it opens."""
    import aiohttp

    async def handshake() -> int:
        async with aiohttp.ClientSession() as session:
            try:
                async with session.ws_connect(ws_url, headers=headers):
                    return 101
            except aiohttp.WSServerHandshakeError as err:
                return err.status

    return asyncio.run(handshake())
