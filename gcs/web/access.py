"""The daemon's front door: the ASGI middleware ``Guard`` decides, before any route runs and
before any request body is read, whether a request may go in at all.

1. **Host** (every request, GET too: telemetry is what an attacker wants). A web page whose DNS
   name is re-pointed at 127.0.0.1 (DNS rebinding) reaches the loopback daemon from the
   operator's own browser, as a page of the same origin, but its requests carry the page's
   name in ``Host``. So the daemon answers only to the names it is reached at: the address of
   the connection (the bind address; for a wildcard bind the machine's address the client
   used) as an IP literal, on loopback also ``localhost``, ``127.0.0.1`` and ``[::1]``, each
   with or without the port it listens on; and the names the operator lists (``gcs daemon
   --allow-host NAME[:PORT]``). Anything else, or no ``Host`` at all (HTTP/1.0), is a 421 whose
   detail names the host and how to allow it.
2. **Origin**: a request that changes something (POST, ...) sent by a page (``Origin``) of a
   site that is not one of those allowed hosts is refused (403): without that, any web page the
   operator visits could send the loopback daemon an abort. It is compared with the allowed
   hosts, never with what ``Host`` says (the attacker writes both).
3. **Token**: when the daemon has one, a request without it is a 401 here, before its body is
   read (an unauthenticated client cannot make the daemon read and decode megabytes).
4. **Body size**: at most ``MAX_BODY_BYTES``; a ``Content-Length`` above it is a 413 before
   anything is read, a chunked body is cut off with a 413 when it passes the cap.

Every refusal here is one line of JSON ``{"detail": ...}`` and closes the connection (the rest of
an unread body is not read either).

The token, carried by a browser: the API takes ``Authorization: Bearer TOKEN``; a browser cannot
put that header on the page it opens, nor on an ``EventSource``. So the operator opens
``/?token=TOKEN`` once: the ``token`` query parameter, or else the ``gcs_token`` cookie, counts
as the token when there is no ``Authorization`` header, and when a query token was accepted the
answer sets the cookie (HttpOnly, SameSite=Strict, so no other site's page can send it) for the
page's later requests. The page then removes the token from the address bar. A browser refused
the page (``GET /`` without a good token) is told this in a few lines of HTML rather than JSON.
"""
from __future__ import annotations

import hmac
import ipaddress
import json
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, quote, unquote, urlsplit

COOKIE = "gcs_token"
SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}
#: names a loopback daemon answers to besides its own address
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
#: the largest request body taken. The largest real one is ``POST /upload``'s list of vehicle
#: names: a few kB even for a fleet of hundreds (``/plan`` takes two numbers, the others nothing),
#: so 64 KiB leaves ten times that room, while a client cannot make the daemon hold more than this
#: per request (the body is read whole before a route decodes it).
MAX_BODY_BYTES = 64 * 1024
ALLOW_HINT = "gcs daemon --allow-host"


# --- host names ----------------------------------------------------------------------------------
def split_authority(text: str) -> tuple[str, int | None]:
    """``NAME``, ``NAME:PORT``, ``[IPv6]`` or ``[IPv6]:PORT`` (a ``Host`` header, an ``Origin``'s
    address) -> (the name in lower case, IP literals in their short form; the port or None).
    ValueError when it is none of these."""
    if text.startswith("["):
        end = text.find("]") + 1
        if end == 0:
            raise ValueError(f"{text!r}: an IPv6 address needs its closing ']'")
    else:
        end = text.find(":") if ":" in text else len(text)
    name, rest = text[:end].lower(), text[end:]
    port = None
    if rest:
        digits = rest[1:]
        if not (rest[0] == ":" and digits.isascii() and digits.isdigit() and 1 <= int(digits) <= 65535):
            raise ValueError(f"{text!r}: the port must be a number 1-65535 after the name")
        port = int(digits)
    if not name:
        raise ValueError(f"{text!r}: no host name")
    return _literal_form(name), port


def _literal_form(name: str) -> str:
    """An IP literal in one spelling (``[0:0::1]`` is ``[::1]``); a name as it is."""
    try:
        if name.startswith("["):
            return f"[{ipaddress.IPv6Address(name[1:-1]).compressed}]"
        return str(ipaddress.IPv4Address(name))
    except ValueError:
        return name


def parse_allowed_host(text: str) -> tuple[str, int | None]:
    """An operator's ``--allow-host`` value: a host name or IP address (IPv6 in brackets),
    optionally with ``:PORT`` (then only that port, e.g. the local end of an ssh tunnel). No
    wildcards: a pattern would let a rebinding name in again. ValueError says what is wrong."""
    from mission_io.fleet import valid_host  # the project's one rule for a host name

    name, port = split_authority(text.strip())
    if name.startswith("["):
        try:
            ipaddress.IPv6Address(name[1:-1])
        except ValueError:
            raise ValueError(f"{text!r}: {name} is not an IPv6 address") from None
    elif not valid_host(name):
        raise ValueError(f"{text!r}: not a host name or IP address (no wildcards; an IPv6 address "
                         "goes in brackets: [fd00::5])")
    return name, port


def local_names(server) -> tuple[set[str], int | None]:
    """The names the connection's own address (ASGI ``scope["server"]``) stands for, and the
    port the daemon listens on there."""
    if not server:
        return set(), None
    address, port = server[0], server[1]
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:  # a Unix socket: nothing to name
        return set(), port
    if ip.version == 6 and ip.ipv4_mapped:  # a dual-stack socket seen from IPv4
        ip = ip.ipv4_mapped
    names = {f"[{ip.compressed}]" if ip.version == 6 else str(ip)}
    if ip.is_loopback:
        names |= set(LOOPBACK_NAMES)
    return names, port


def host_allowed(name: str, port: int | None, server, allowed) -> bool:
    """Whether ``name[:port]`` (from ``split_authority``) is one of the daemon's names on the
    connection ``server``, or one of ``allowed`` (operator's (name, port or None) pairs)."""
    own, listening = local_names(server)
    if name in own and port in (None, listening):
        return True
    return any(name == n and (port in (None, listening) if p is None else port == p) for n, p in allowed)


def describe_hosts(server, allowed) -> str:
    """What the daemon answers to, for a refusal (one line)."""
    own, listening = local_names(server)
    names = [n for n in LOOPBACK_NAMES if n in own] + sorted(own - set(LOOPBACK_NAMES))
    names = list(dict.fromkeys(names + [n for n, p in allowed if p is None]))
    text = ", ".join(names) + (f" (with or without :{listening})" if names and listening else "")
    return "; ".join([text] * bool(names) + [f"{n}:{p}" for n, p in allowed if p is not None]) or "no name"


WILDCARD_BINDS = ("0.0.0.0", "::", "")


def bind_names(host: str, allowed=()) -> tuple[tuple[str, int | None], ...]:
    """``allowed`` and, for a daemon bound to a host *name*, that name (an address bound to is
    allowed by the connection's own address already)."""
    try:
        ipaddress.ip_address(host)
        return tuple(allowed)
    except ValueError:
        return tuple(allowed) if host in WILDCARD_BINDS else (*allowed, parse_allowed_host(host))


def describe_bind(host: str, port: int, allowed) -> str:
    """What a daemon bound to ``host:port`` answers to, for its start-up line."""
    if host in WILDCARD_BINDS:
        names = ", ".join(["this machine's IP addresses", *(n for n, p in allowed if p is None)])
        return "; ".join([f"{names} (with or without :{port})", *(f"{n}:{p}" for n, p in allowed if p is not None)])
    return describe_hosts(("127.0.0.1" if host == "localhost" else host, port), allowed)


# --- the middleware ---------------------------------------------------------------------------------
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


def _shown(raw: bytes) -> str:
    """A header value to quote in a refusal: short, printable."""
    text = raw.decode("latin-1")
    return text if len(text) <= 80 else text[:80] + "..."


class Refused(Exception):
    """A request the guard does not let in: its status, one-line detail and extra headers."""

    def __init__(self, status: int, detail: str, headers=()):
        super().__init__(detail)
        self.status, self.detail, self.headers = status, detail, list(headers)


class Guard:
    """ASGI middleware: allowed hosts, same-site writes, the token, then a capped body (see the
    module's docstring). ``token``: the daemon's (None: none needed); ``allow_hosts``: the
    operator's (name, port or None) pairs from ``parse_allowed_host``."""

    def __init__(self, app, token: str | None = None, allow_hosts=(), max_body_bytes: int = MAX_BODY_BYTES):
        self.app = app
        self.token = token
        self.allow_hosts = tuple(allow_hosts)
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] == "websocket":  # none served: refused before anything (uvicorn answers 403)
            return await send({"type": "websocket.close", "code": 1008})
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        page = scope["path"] == "/" and scope["method"] == "GET"
        try:
            self.check_host(scope)
            self.check_origin(scope)
            query = self.check_token(scope)
            receive = await self.capped_body(scope, receive)
        except Refused as r:
            if r.status == 401 and page:
                return await _answer(send, 401, REFUSED_PAGE, b"text/html; charset=utf-8", r.headers)
            return await _answer(send, r.status, json.dumps({"detail": r.detail}).encode(), headers=r.headers)
        if receive is None:
            return None  # the client went away during its body
        if not query:
            return await self.app(scope, receive, send)

        async def with_cookie(message):
            """A query token that was accepted goes into the cookie for the page's later requests."""
            if message["type"] == "http.response.start" and message["status"] < 400:
                cookie = f"{COOKIE}={quote(query, safe='')}; Path=/; HttpOnly; SameSite=Strict".encode("latin-1")
                message = dict(message, headers=list(message.get("headers", [])) + [(b"set-cookie", cookie)])
            await send(message)
        return await self.app(scope, receive, with_cookie)

    def check_host(self, scope) -> None:
        hosts = [v for k, v in scope.get("headers", []) if k == b"host"]
        server = scope.get("server")
        if not hosts:
            listening = local_names(server)[1]
            raise Refused(421, "refused: the request has no Host header (HTTP/1.0?): send the daemon's address "
                               f"in it, e.g. Host: 127.0.0.1:{listening or 'PORT'}")
        try:
            if len(hosts) > 1:
                raise ValueError("two Host headers")
            name, port = split_authority(hosts[0].decode("latin-1"))
        except ValueError:
            name, port = None, None
        if name is None or not host_allowed(name, port, server, self.allow_hosts):
            raise Refused(421, f"refused: Host {_shown(hosts[0])!r} is not a name of this daemon (it answers to "
                               f"{describe_hosts(server, self.allow_hosts)}); if that name is yours, start it with "
                               f"{ALLOW_HINT} {name or 'NAME'}")

    def check_origin(self, scope) -> None:
        if scope["method"] in SAFE_METHODS:
            return
        origin = _header(scope, b"origin")
        if origin is None:
            return  # not sent by a browser page (curl, gcs --daemon, urllib)
        try:
            parts = urlsplit(origin.decode("latin-1"))
            name, port = split_authority(parts.netloc)
            same = parts.scheme in ("http", "https") and host_allowed(name, port, scope.get("server"),
                                                                      self.allow_hosts)
        except ValueError:  # "null" (a sandboxed frame, a file), or no address at all
            same = False
        if not same:
            raise Refused(403, f"refused: a request from another site's page (Origin {_shown(origin)!r})")

    def check_token(self, scope) -> str | None:
        """The token's check (constant time); returns a query token that was accepted."""
        query = None
        auth = _header(scope, b"authorization")
        if auth is not None:
            scheme, _, value = auth.decode("latin-1").partition(" ")
            presented = value.strip() if scheme.lower() == "bearer" else None
        else:
            query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [None])[0]
            presented = query or _cookie_token(scope)
        if self.token is None:
            return None
        if presented is None or not hmac.compare_digest(presented.encode(), self.token.encode()):
            raise Refused(401, "missing or wrong token: send Authorization: Bearer TOKEN",
                          [(b"www-authenticate", b"Bearer")])
        return query

    async def capped_body(self, scope, receive):
        """``receive`` for the app: the request body read here whole, at most ``max_body_bytes``
        (413 past it), then the server's own ``receive`` (the disconnect a stream waits for).
        None: the client went away before its body was in."""
        cap = self.max_body_bytes
        length = _header(scope, b"content-length")
        too_big = Refused(413, f"refused: the request body is over {cap} bytes, the most this daemon takes")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                raise Refused(400, f"bad Content-Length {_shown(length)!r}") from None
            if declared > cap:
                raise too_big
            if declared == 0:
                return receive
        elif _header(scope, b"transfer-encoding") is None:
            return receive  # no body
        parts, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return None
            parts.append(message.get("body", b""))
            size += len(parts[-1])
            if size > cap:
                raise too_big
            more = message.get("more_body", False)
        body, replayed = b"".join(parts), False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()
        return replay


REFUSED_PAGE = b"""<!doctype html><html lang="en"><head><meta charset="utf-8"><title>LRCG ground station</title>
<style>body{font:15px system-ui,sans-serif;background:#15191f;color:#e6e9ee;margin:4em auto;max-width:36em}
code{background:#262d37;padding:1px 5px;border-radius:3px}</style></head><body>
<h1>The token is missing or wrong</h1>
<p>This daemon needs its token. Open <code>/?token=TOKEN</code> once (the token of <code>--token-file</code>
or <code>$GCS_DAEMON_TOKEN</code>); the page then keeps it in a cookie for this browser.</p></body></html>"""


async def _answer(send, status: int, body: bytes, kind: bytes = b"application/json", headers=()) -> None:
    """A whole answer from the guard; the connection closes after it (a body may be left unread)."""
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", kind), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close"), *headers]})
    await send({"type": "http.response.body", "body": body})
