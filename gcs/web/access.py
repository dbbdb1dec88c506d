"""The daemon's token, carried by a browser.

The API takes ``Authorization: Bearer TOKEN``; a browser cannot put that header on the page it
opens, nor on an ``EventSource``. So the operator opens ``/?token=TOKEN`` once: this middleware
turns the ``token`` query parameter, or else the ``gcs_token`` cookie, into that header before
the daemon's own check sees the request (the check itself is unchanged: a wrong token is still a
401), and when a query token was accepted it sets the cookie (HttpOnly, SameSite=Strict, so no
other site's page can send it) for the page's later requests. The page then removes the token
from the address bar.

A request that changes something (POST, ...) whose ``Origin`` is another site than the one it
was sent to is refused (403): without that, any web page the operator visits could send the
loopback daemon an abort.
"""
from __future__ import annotations

from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, quote, unquote, urlsplit

COOKIE = "gcs_token"
SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}


def _header(scope, name: bytes) -> bytes | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return v
    return None


def _cookie_token(scope) -> str | None:
    raw = _header(scope, b"cookie")
    if not raw:
        return None
    jar = SimpleCookie()
    try:
        jar.load(raw.decode("latin-1"))
    except CookieError:  # a malformed cookie header is no token
        return None
    morsel = jar.get(COOKIE)
    return unquote(morsel.value) if morsel else None


def _same_origin(scope) -> bool:
    origin = _header(scope, b"origin")
    if origin is None:
        return True  # not sent by a browser page (curl, gcs --daemon, urllib)
    host = _header(scope, b"host")
    return host is not None and urlsplit(origin.decode("latin-1")).netloc.encode("latin-1") == host


class BrowserToken:
    """ASGI middleware: query or cookie token -> Authorization header; cross-site writes refused."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        if scope["method"] not in SAFE_METHODS and not _same_origin(scope):
            return await _refuse(send, b'{"detail":"refused: a request from another site\'s page"}')
        if _header(scope, b"authorization") is not None:
            return await self.app(scope, receive, send)
        query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [None])[0]
        token = query or _cookie_token(scope)
        if not token:
            return await self.app(scope, receive, send)
        scope = dict(scope, headers=list(scope["headers"]) + [(b"authorization", f"Bearer {token}".encode())])
        if not query:
            return await self.app(scope, receive, send)

        async def send_with_cookie(message):
            if message["type"] == "http.response.start" and message["status"] < 400:
                cookie = f"{COOKIE}={quote(token, safe='')}; Path=/; HttpOnly; SameSite=Strict".encode("latin-1")
                message = dict(message, headers=list(message.get("headers", [])) + [(b"set-cookie", cookie)])
            await send(message)
        return await self.app(scope, receive, send_with_cookie)


async def _refuse(send, body: bytes) -> None:
    await send({"type": "http.response.start", "status": 403,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
