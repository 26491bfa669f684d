"""The studio's token: bound beyond localhost, the page and its websocket are refused (HTTP 403, before
any data or control) to a browser that does not bring the token printed at start.

    token = new_token()
    with page.hooked(lambda inner: gate(token, inner)) as made:   # while the viser server is made
        server = viser.ViserServer(host="0.0.0.0", port=8080)        # (its one listener)
    if not made: ...                         # viser changed: stop the server, refuse (Studio does)
    url = f"http://0.0.0.0:8080/?token={token}"

The address printed carries the token in its query; the answer to it sets a cookie (HttpOnly,
SameSite=Strict) that the page's websocket handshake then carries — viser's page opens its websocket
at its own address without the query. Every HTTP request and every websocket handshake without the
token (in the query or the cookie) is answered 403: a page without it gets no scene, no panels, and
nothing it sends reaches the studio. viser takes no request hook, so `page.hooked` wraps the request hook
viser gives `websockets.asyncio.server.serve` while the server is made (and says so if viser no longer
calls it there: the studio then stops it and refuses to serve beyond localhost).
"""

from __future__ import annotations

import hashlib
import hmac
import http
import secrets
from collections.abc import Callable
from http.cookies import SimpleCookie
from typing import Any
from urllib.parse import parse_qs, urlsplit

#: the token's length (bytes of randomness, URL-safe base64 in the address)
TOKEN_BYTES = 16
REFUSED = "poda studio: this page needs its token: open the address the studio printed at start\n"


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def cookie_name(token: str) -> str:
    """The cookie of this studio's token (named after it: studios on other ports keep theirs)."""
    return "poda_studio_" + hashlib.sha256(token.encode()).hexdigest()[:12]


def carries(token: str, path: str, cookie_header: str | None) -> tuple[bool, bool]:
    """(whether a request for `path` with `cookie_header` carries `token`, whether in its query)."""
    in_query = any(hmac.compare_digest(t, token) for t in parse_qs(urlsplit(path).query).get("token", []))
    jar: SimpleCookie = SimpleCookie()
    try:
        jar.load(cookie_header or "")
    except Exception:  # noqa: BLE001 - a malformed cookie header carries no token
        jar = SimpleCookie()
    morsel = jar.get(cookie_name(token))
    return in_query or (morsel is not None and hmac.compare_digest(morsel.value, token)), in_query


def gate(token: str, inner: Callable[[Any, Any], Any] | None) -> Callable[[Any, Any], Any]:
    """A websockets `process_request` hook: `inner`'s answer (viser's files; None lets a websocket
    handshake go on) for a request carrying `token`, with the cookie set when it came in the query;
    403 for any other."""
    def process_request(connection: Any, request: Any) -> Any:
        ok, in_query = carries(token, request.path, request.headers.get("Cookie"))
        if not ok:
            return connection.respond(http.HTTPStatus.FORBIDDEN, REFUSED)
        response = inner(connection, request) if inner is not None else None
        if response is not None and in_query:
            response.headers["Set-Cookie"] = f"{cookie_name(token)}={token}; Path=/; HttpOnly; SameSite=Strict"
        return response
    return process_request
