"""Who may use a ``bnash play`` server: anyone on this machine on loopback; beyond it, only a client
that presents the server's secret.

The secret comes from the environment (``BNASH_PLAY_SECRET``), never from the command line, so it
stays out of shell histories, process lists and Hydra's saved configs, and bnash never prints or
logs it. With a secret set, every route asks for it, the page and its files included:

- ``Authorization: Bearer <secret>`` (scripts, the benchmarks' clients);
- or, in a browser, the link ``/?key=<secret>``: the server answers with a cookie that proves the
  secret (an HMAC of it, not the secret itself, HttpOnly, SameSite=Strict) and redirects to the
  same page without the key, so the key leaves the address bar; the page's script, websocket and
  API calls then carry the cookie.

Secrets are compared in constant time (:func:`hmac.compare_digest`).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
from collections.abc import Awaitable, Callable
from typing import Final

from aiohttp import web

SECRET_ENV: Final = "BNASH_PLAY_SECRET"
MIN_SECRET_CHARS: Final = 16
COOKIE: Final = "bnash_key"
_COOKIE_CONTEXT: Final = b"bnash play cookie v1"

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine only (127.0.0.0/8, ::1 or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a name other than localhost: it may resolve anywhere
        return False


def secret_from_env() -> str | None:
    """The server's secret from ``BNASH_PLAY_SECRET``; None if unset or empty."""
    return os.environ.get(SECRET_ENV) or None


def check_exposure(host: str, secret: str | None, command: str = "bnash play") -> None:
    """Refuse, in one line, a server beyond loopback without a secret, or with a short one."""
    if secret is not None and len(secret) < MIN_SECRET_CHARS:
        raise ValueError(f"{SECRET_ENV} must be at least {MIN_SECRET_CHARS} characters, got {len(secret)}"
                         " (e.g. python -c 'import secrets; print(secrets.token_urlsafe(32))')")
    if secret is None and not is_loopback(host):
        raise ValueError(f"host={host} serves beyond this machine: set {SECRET_ENV} (at least {MIN_SECRET_CHARS}"
                         f" characters) so that every page and API asks for it, or use host=127.0.0.1; {command}"
                         " serves plain HTTP, so put TLS in front of it (see the README)")


class KeyGate:
    """Asks a request for a key: ``Authorization: Bearer <key>``, or the cookie that the link
    ``?key=<key>`` sets (an HMAC, ``cookie_value``, HttpOnly, SameSite=Strict) while redirecting to the
    same page without the key. ``is_key`` compares a presented key in constant time. ``bnash play``'s
    secret and ``bnash study run``'s researcher page are gates of this kind."""

    def __init__(self, is_key: Callable[[str], bool], cookie: str, cookie_value: str, refusal: str) -> None:
        self._is_key, self.cookie, self.cookie_value, self.refusal = is_key, cookie, cookie_value, refusal

    def presented(self, request: web.Request) -> bool:
        """Whether ``request`` carries the key: as a bearer token or as the cookie."""
        auth = request.headers.get("Authorization", "")
        if auth.startswith("Bearer ") and self._is_key(auth[len("Bearer "):]):
            return True
        cookie = request.cookies.get(self.cookie)
        return cookie is not None and hmac.compare_digest(cookie.encode(), self.cookie_value.encode())

    def follow_key_link(self, request: web.Request) -> None:
        """If ``request`` is the link with the key, raise the redirect that proves it in a cookie and
        sends the browser on without the key."""
        key = request.query.get("key")
        if key is not None and request.method == "GET" and self._is_key(key):
            found = web.HTTPSeeOther(location=str(request.rel_url.without_query_params("key")))
            found.set_cookie(self.cookie, self.cookie_value, httponly=True, samesite="Strict")
            raise found

    def check(self, request: web.Request) -> None:
        """Follow the key link, or raise 401 unless the request carries the key."""
        self.follow_key_link(request)
        if not self.presented(request):
            raise web.HTTPUnauthorized(text=self.refusal)

    @web.middleware
    async def middleware(self, request: web.Request, handler: Handler) -> web.StreamResponse:
        """Every route asks for the key."""
        self.check(request)
        return await handler(request)


class SharedSecret(KeyGate):
    """The aiohttp middleware that asks every request for the secret (see the module docstring)."""

    def __init__(self, secret: str) -> None:
        self._digest = hashlib.sha256(secret.encode()).digest()
        super().__init__(self._is_secret, COOKIE, hmac.new(secret.encode(), _COOKIE_CONTEXT, hashlib.sha256).hexdigest(),
                         "this server asks for its secret: open the link with ?key=<secret>,"
                         " or send 'Authorization: Bearer <secret>'\n")

    def _is_secret(self, presented: str) -> bool:
        return hmac.compare_digest(hashlib.sha256(presented.encode()).digest(), self._digest)
