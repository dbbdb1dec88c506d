"""The daemon's token, carried by a browser.

The API takes ``Authorization: Bearer TOKEN``; a browser cannot put that header on the page it
opens, nor on an ``EventSource``. So the operator opens ``/?token=TOKEN`` once: this middleware
turns the ``token`` query parameter, or else the ``gcs_token`` cookie, into that header before
the daemon's own check sees the request (the check itself is unchanged: a wrong token is still a
401), and when a query token was accepted it sets the cookie (HttpOnly, SameSite=Strict, so no
other site's page can send it) for the page's later requests. The page then removes the token
from the address bar. A browser refused the page (``GET /`` without a good token) is told this
in a few lines of HTML rather than the API's JSON.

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
            return await _answer(send, 403, b'{"detail":"refused: a request from another site\'s page"}')
        query, token = None, None
        if _header(scope, b"authorization") is None:
            query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [None])[0]
            token = query or _cookie_token(scope)
        if token:
            scope = dict(scope, headers=list(scope["headers"]) + [(b"authorization", f"Bearer {token}".encode())])
        page = scope["path"] == "/" and scope["method"] == "GET"
        if not query and not page:
            return await self.app(scope, receive, send)
        refused = False

        async def send_for_browser(message):
            """The cookie with a query token that was accepted; a page that says how to get in, not
            the API's JSON, to a browser that was refused the page."""
            nonlocal refused
            if message["type"] == "http.response.start":
                if page and message["status"] == 401:
                    refused = True
                    return await _answer(send, 401, REFUSED_PAGE, b"text/html; charset=utf-8")
                if query and message["status"] < 400:
                    cookie = f"{COOKIE}={quote(query, safe='')}; Path=/; HttpOnly; SameSite=Strict".encode("latin-1")
                    message = dict(message, headers=list(message.get("headers", [])) + [(b"set-cookie", cookie)])
            elif refused:
                return None  # the API's own body of the refusal
            await send(message)
        return await self.app(scope, receive, send_for_browser)


REFUSED_PAGE = b"""<!doctype html><html lang="en"><head><meta charset="utf-8"><title>LRCG ground station</title>
<style>body{font:15px system-ui,sans-serif;background:#15191f;color:#e6e9ee;margin:4em auto;max-width:36em}
code{background:#262d37;padding:1px 5px;border-radius:3px}</style></head><body>
<h1>The token is missing or wrong</h1>
<p>This daemon needs its token. Open <code>/?token=TOKEN</code> once (the token of <code>--token-file</code>
or <code>$GCS_DAEMON_TOKEN</code>); the page then keeps it in a cookie for this browser.</p></body></html>"""


async def _answer(send, status: int, body: bytes, kind: bytes = b"application/json") -> None:
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", kind), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
