"""The HTTP side of the click server (:class:`~bedtask.pickpoints.webclick.ClickServer`): who may talk to it,
its interface, and the request handler that enforces both (:class:`ClickHandler`).  Nothing but the standard
library's ``http.server`` is used.  The page is ``static/click.html`` (plain HTML/CSS/JS, no external
resources).

Who may talk to it
------------------

Any web page open in the operator's browser can send requests to a server on
``127.0.0.1``, so every request is checked before it is routed:

* **Host** must be the address the server is reached at — ``127.0.0.1:PORT``
  or ``localhost:PORT`` (``[::1]:PORT`` when bound there; for a wildcard bind
  also this machine's name and any IP address) — else **421**: a page on
  another domain that re-binds its name to ``127.0.0.1`` is refused.
* **Origin**, when present, must be the server's own (``http://`` + Host), and
  ``Sec-Fetch-Site``, when present, ``same-origin`` or ``none``, else **403**:
  a cross-origin ``POST`` from another page is refused.
* A random per-server **token** (:attr:`~bedtask.pickpoints.webclick.ClickServer.token`) must come with
  every request, as the ``token`` query parameter or the ``X-Bedtask-Token``
  header, else **403**.  It is part of :attr:`~bedtask.pickpoints.webclick.ClickServer.url` (the address to
  open: ``http://127.0.0.1:PORT/?token=...``) and the page sends it on each call.
  Only ``/favicon.ico`` (204) needs none.
* A client has ``client_timeout`` seconds to send each whole request (an idle
  kept-alive connection as long); a silent or trickling client is cut off
  (**408** if it had sent part of a request) and holds no thread longer.
* Malformed requests get a 4xx with a short JSON ``{"error": ...}``: a bad
  request line or header, ``Content-Length`` or chunked body (400), a body over
  :data:`MAX_BODY` bytes (413), a click that is not ``application/json`` (415)
  or not a flat JSON object of finite in-range numbers (400), an unknown path
  (404), a method the path does not take (405).  Nothing is printed: the
  server logs through :mod:`logging` (``debug``), never a traceback on stderr.

HTTP interface (all JSON unless noted; nothing is cached; every call carries the token)
---------------------------------------------------------------------------------------

``GET /``
    the page.
``GET /api/state?after=VERSION&wait=SECONDS``
    the current request (or ``null``) and the state ``version``.  With
    ``after`` the answer is held until the version differs from it or
    ``wait`` seconds (at most 25) pass — a long poll, so the page learns of a
    new request at once and its loop runs without timers (which browsers
    throttle in hidden tabs).  Every call is a **heartbeat**: it tells the
    server a page is open, and so does a held poll every half second while its
    connection stays open (a page closed during one is noticed at once).
``GET /api/image/REQUEST_ID/KIND.png``
    the request's image ``KIND`` (``depth`` or ``rgb``) as PNG; 404 for a
    request that is not the current one.
``POST /api/click`` with ``{"request_id": ..., "u": ..., "v": ...}``
    the click, in image pixels of the request's images.  200 with the click
    accepted; **400** with a message for a malformed body or a pixel outside
    the image; **409** with a message when ``request_id`` is not the current
    open request (stale, foreign, withdrawn, or already answered).
``POST /api/closed``
    the page-unload beacon (``navigator.sendBeacon`` on ``pagehide``); 204.

"""

from __future__ import annotations

import hmac
import io
import ipaddress
import json
import logging
import math
import re
import select
import socket
import time
from dataclasses import dataclass
from functools import cache
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from typing import Any
from urllib.parse import parse_qs

from ..errors import clip

log = logging.getLogger(__name__)

#: Largest request body accepted, bytes.
MAX_BODY = 4096
#: The header that may carry the token instead of the ``token`` query parameter.
TOKEN_HEADER = "X-Bedtask-Token"
#: The bind addresses that mean "every interface".
WILDCARDS = ("0.0.0.0", "::", "")

_DIGITS = re.compile(r"[0-9]{1,10}")
#: The page's Content-Security-Policy: nothing but this server, no framing.
_PAGE_CSP = ("default-src 'none'; img-src 'self'; connect-src 'self'; style-src 'unsafe-inline'; "
             "script-src 'unsafe-inline'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


@cache
def page() -> bytes:
    """The click page, ``static/click.html``."""
    return files(__package__).joinpath("static", "click.html").read_bytes()


@dataclass(frozen=True)
class Access:
    """Who a click server answers: the ``Host`` values (lower case, with the port) of the address it is bound to,
    whether any IP address is (a wildcard bind), its port, and the token every request must carry."""

    hosts: frozenset[str]
    any_ip: bool
    port: int
    token: bytes

    @classmethod
    def of(cls, host: str, port: int, token: str) -> Access:
        """Who a server bound to ``host``:``port`` with ``token`` answers."""
        names = {"localhost"}
        wildcard = host in WILDCARDS
        if wildcard:
            names |= {"127.0.0.1", "[::1]", socket.gethostname(), socket.getfqdn()}
        else:
            names.add(f"[{host}]" if ":" in host else host)
        hosts = {f"{n.lower()}:{port}" for n in names if n}
        if port == 80:
            hosts |= {n.lower() for n in names if n}
        return cls(frozenset(hosts), wildcard, port, token.encode())

    def host_ok(self, host: str) -> bool:
        """Whether the server answers for the ``Host`` header ``host``."""
        host = host.strip().lower()
        if host in self.hosts:
            return True
        if not self.any_ip:
            return False
        name, sep, port = host.rpartition(":")
        if not sep or port != str(self.port):
            return False
        try:
            ipaddress.ip_address(name[1:-1] if name.startswith("[") and name.endswith("]") else name)
        except ValueError:
            return False
        return True

    def token_ok(self, given: str | None) -> bool:
        """Whether ``given`` is the token (compared in constant time)."""
        return given is not None and hmac.compare_digest(given.encode("utf-8", "replace"), self.token)


class ClickHTTPServer(ThreadingHTTPServer):
    """The click server's HTTP server: a thread per connection, answering for ``app`` (the
    :class:`~bedtask.pickpoints.webclick.ClickServer`) until it is ``stopped``."""

    daemon_threads = True
    allow_reuse_address = True
    #: the :class:`~bedtask.pickpoints.webclick.ClickServer` it answers for (not imported here: it imports this)
    app: Any
    #: set when the app stops it: a connection then answers nothing more
    stopped = False

    def handle_error(self, request, client_address) -> None:
        """Whatever a connection raised past the handler: a debug log line, not a traceback on stderr."""
        log.debug("click server: connection from %s failed", client_address, exc_info=True)


class ClickHTTPServer6(ClickHTTPServer):
    """:class:`ClickHTTPServer` on an IPv6 address."""

    address_family = socket.AF_INET6


def _short(value: object, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    return clip(repr(value), limit)


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


class _Refused(Exception):
    """A request refused before it is routed: ``status`` and the error message."""

    def __init__(self, status: int, message: str, headers: tuple[tuple[str, str], ...] = ()) -> None:
        super().__init__(message)
        self.status, self.message, self.headers = status, message, headers


class _DeadlineReader(io.RawIOBase):
    """The connection's input, every read bounded by the handler's deadline for the current request."""

    def __init__(self, sock: socket.socket, handler: ClickHandler) -> None:
        super().__init__()
        self._sock, self._handler = sock, handler

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        left = self._handler.deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("the client did not send its request in time")
        self._sock.settimeout(left)
        n = self._sock.recv_into(buf)
        if n:
            self._handler.partial = True
        return n


class ClickHandler(BaseHTTPRequestHandler):
    """One connection to the click server: each request checked (:meth:`_check`), then routed to the app."""

    server: ClickHTTPServer
    protocol_version = "HTTP/1.1"
    server_version = "bedtask-click/1"
    #: the routes: path -> methods it takes (``/api/image/...`` is matched by prefix)
    ROUTES = {"/": ("GET", "HEAD"), "/index.html": ("GET", "HEAD"), "/favicon.ico": ("GET", "HEAD"),
              "/api/state": ("GET", "HEAD"), "/api/image/": ("GET", "HEAD"), "/api/click": ("POST",),
              "/api/closed": ("POST",)}

    deadline = 0.0
    partial = False

    def setup(self) -> None:
        super().setup()
        self.rfile.close()  # replaced by a reader that enforces the per-request deadline
        self.rfile = io.BufferedReader(_DeadlineReader(self.connection, self))

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - the base class's name
        log.debug("%s %s", self.address_string(), format % args)

    # -- one request ------------------------------------------------------------------
    def handle_one_request(self) -> None:
        """Read one request within ``client_timeout`` seconds and answer it (the base class's loop, bounded)."""
        app = self.server.app
        self.deadline = time.monotonic() + app.client_timeout
        self.partial = False
        self._body_left = 0
        self.command, self.requestline, self.request_version = "", "", "HTTP/1.1"  # until the request line is read
        try:
            self.raw_requestline = self.rfile.readline(65537)
            if not self.raw_requestline or self.server.stopped:
                self.close_connection = True  # gone, or the server stopped: nothing more on this connection
                return
            if len(self.raw_requestline) > 65536:
                self.send_error(HTTPStatus.REQUEST_URI_TOO_LONG, "the request line is too long")
                return
            if not self.parse_request():
                return
            self._dispatch()
            self.wfile.flush()
        except TimeoutError:
            self.close_connection = True
            if self.partial:
                log.debug("click server: %s was too slow to send its request", self.address_string())
                self._try(lambda: self._error(HTTPStatus.REQUEST_TIMEOUT, "the request was not sent in time"))
        except OSError:  # the client went away
            self.close_connection = True

    def _try(self, reply) -> None:
        try:
            reply()
            self.wfile.flush()
        except OSError:
            pass

    def parse_request(self) -> bool:
        if not super().parse_request():
            return False
        if self.request_version == "HTTP/0.9":
            self.send_error(HTTPStatus.BAD_REQUEST, "HTTP/0.9 is not served")
            return False
        return True

    def send_error(self, code: int, message: str | None = None, explain: str | None = None) -> None:
        """Every error the base class finds (a bad request line or header) as a short JSON reply."""
        self.log_error("code %d, message %s", code, message)
        if getattr(self, "request_version", "HTTP/0.9") == "HTTP/0.9":
            self.request_version = "HTTP/1.0"  # so that the reply has a status line
        try:
            status = HTTPStatus(code)
        except ValueError:
            status = HTTPStatus.BAD_REQUEST
        self._error(status, clip(message, 120) if message else status.phrase)

    # -- replies ------------------------------------------------------------------
    def _send(self, status: int, body: bytes, ctype: str, headers: tuple[tuple[str, str], ...] = ()) -> None:
        self.connection.settimeout(self.server.app.client_timeout)  # a client that does not read is cut off too
        if status >= 400:
            self._discard_body()
            self.close_connection = True
        if self.server.stopped:
            self.close_connection = True
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("X-Frame-Options", "DENY")
        for name, value in headers:
            self.send_header(name, value)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD" and body:
            self.wfile.write(body)

    def _json(self, status: int, obj, headers: tuple[tuple[str, str], ...] = ()) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json", headers)

    def _error(self, status: int, message: str, headers: tuple[tuple[str, str], ...] = ()) -> None:
        self._json(status, {"error": message}, headers)

    def _discard_body(self) -> None:
        """Read what is left of a refused request's body (at most a little, within the deadline), so that
        closing the connection does not reset it before the client has read the answer."""
        left, self._body_left = min(getattr(self, "_body_left", 0), 16 * MAX_BODY), 0
        try:
            while left > 0:
                chunk = self.rfile.read1(left)
                if not chunk:
                    break
                left -= len(chunk)
        except (OSError, ValueError):
            pass

    def _peer_open(self) -> bool:
        """Whether the client is still connected (a browser sends nothing while it awaits an answer,
        so a readable socket that reads as end-of-file means the page has gone)."""
        try:
            readable, _, _ = select.select([self.connection], [], [], 0)
            if not readable:
                return True
            return self.connection.recv(1, socket.MSG_PEEK) != b""
        except (OSError, ValueError):
            return False

    # -- checks -----------------------------------------------------------------------
    def _one_header(self, name: str) -> str | None:
        values = self.headers.get_all(name) or []
        if len(values) > 1:
            raise _Refused(HTTPStatus.BAD_REQUEST, f"more than one {name} header")
        return values[0] if values else None

    def _check(self, query: dict[str, list[str]], path: str) -> None:
        """Refuse (raise :class:`_Refused`) what is not from the operator's page: Host, Origin, token."""
        app = self.server.app
        host = self._one_header("Host")
        if host is None:
            raise _Refused(HTTPStatus.BAD_REQUEST, "no Host header")
        if not app.access.host_ok(host):
            raise _Refused(HTTPStatus.MISDIRECTED_REQUEST, "this server does not answer for that Host")
        origin = self._one_header("Origin")
        if origin is not None and origin.strip().lower() != "http://" + host.strip().lower():
            raise _Refused(HTTPStatus.FORBIDDEN, "cross-origin requests are refused")
        site = self._one_header("Sec-Fetch-Site")
        if site is not None and site.strip().lower() not in ("same-origin", "none"):
            raise _Refused(HTTPStatus.FORBIDDEN, "cross-site requests are refused")
        if self.headers.get_all("Transfer-Encoding"):
            raise _Refused(HTTPStatus.BAD_REQUEST, "chunked bodies are not accepted: send a Content-Length")
        length = self._one_header("Content-Length")
        if length is not None:
            if not _DIGITS.fullmatch(length.strip()):
                raise _Refused(HTTPStatus.BAD_REQUEST, "bad Content-Length")
            self._body_left = int(length.strip())
        if path == "/favicon.ico":
            return
        given = query.get("token", [None])[0]
        header = self._one_header(TOKEN_HEADER)
        if not app.access.token_ok(given if given is not None else header):
            raise _Refused(HTTPStatus.FORBIDDEN, "missing or wrong token: open the address bedtask printed")

    def _read_json(self) -> object:
        """The request body as JSON; :class:`_Refused` if it is too large, not JSON or nested too deep."""
        length = self._body_left
        if length > MAX_BODY:
            raise _Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body larger than {MAX_BODY} bytes")
        if self.headers.get_content_type() != "application/json":
            raise _Refused(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "the body must be application/json")
        raw = self.rfile.read(length) if length else b""
        self._body_left = 0
        if len(raw) < length:
            raise _Refused(HTTPStatus.BAD_REQUEST, "the body is shorter than its Content-Length")
        try:
            return json.loads(raw.decode("utf-8") or "null", parse_constant=_no_constant)
        except RecursionError:
            raise _Refused(HTTPStatus.BAD_REQUEST, "the body is not JSON: nested too deep") from None
        except ValueError as exc:  # also UnicodeDecodeError and json.JSONDecodeError
            raise _Refused(HTTPStatus.BAD_REQUEST, f"the body is not JSON: {clip(str(exc), 120)}") from None

    # -- routes ---------------------------------------------------------------------
    def _dispatch(self) -> None:
        path, _, query_text = self.path.partition("?")
        path = path.partition("#")[0]
        try:
            if not path.startswith("/") or path.startswith("//"):
                raise _Refused(HTTPStatus.BAD_REQUEST, "the request target must be a path")
            try:
                query = parse_qs(query_text, max_num_fields=32)
            except ValueError:
                raise _Refused(HTTPStatus.BAD_REQUEST, "malformed query") from None
            self._check(query, path)
            route = "/api/image/" if path.startswith("/api/image/") else path
            methods = self.ROUTES.get(route)
            if methods is None:
                raise _Refused(HTTPStatus.NOT_FOUND, f"no such page: {_short(path, 80)}")
            if self.command not in methods:
                raise _Refused(HTTPStatus.METHOD_NOT_ALLOWED, f"{_short(self.command, 20)} is not allowed here",
                               (("Allow", ", ".join(methods)),))
            if self.command == "POST":
                self._post(path)
            elif self._body_left:
                raise _Refused(HTTPStatus.BAD_REQUEST, f"a {self.command} takes no body")
            else:
                self._get(path, query)
        except _Refused as refused:
            self._error(refused.status, refused.message, refused.headers)
        except OSError:  # the client went away or was too slow: handle_one_request closes the connection
            raise
        except Exception as exc:  # a bug: a short answer and a log line, not a traceback on stderr
            log.warning("click server: %s %s failed: %r", self.command, _short(path, 80), exc)
            log.debug("click server: the failure", exc_info=True)
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, "internal error")

    def _get(self, path: str, query: dict[str, list[str]]) -> None:
        app = self.server.app
        if path in ("/", "/index.html"):
            self._send(200, page(), "text/html; charset=utf-8", (("Content-Security-Policy", _PAGE_CSP),))
        elif path == "/api/state":
            try:
                after = int(query["after"][0]) if "after" in query else None
                wait = float(query.get("wait", ["0"])[0])
            except ValueError:
                raise _Refused(HTTPStatus.BAD_REQUEST, "after must be an integer and wait a number of seconds") \
                    from None
            state = app.wait_state(after, wait if math.isfinite(wait) else 0.0, self._peer_open)
            if state is None:
                self.close_connection = True
            else:
                self._json(200, state)
        elif path.startswith("/api/image/"):
            rest = path[len("/api/image/"):].split("/")
            if len(rest) != 2 or not rest[1].endswith(".png"):
                raise _Refused(HTTPStatus.NOT_FOUND, "no such image")
            png = app.image(rest[0], rest[1][:-4])
            if png is None:
                raise _Refused(HTTPStatus.NOT_FOUND, f"no image {_short(rest[1])} for request {_short(rest[0])} "
                                                     "(not the current request)")
            self._send(200, png, "image/png")
        else:  # /favicon.ico
            self._send(204, b"", "image/x-icon")

    def _post(self, path: str) -> None:
        app = self.server.app
        if path == "/api/click":
            status, reply = app.answer(self._read_json())
            self._json(status, reply)
        else:  # /api/closed: the beacon's body (if any) is not looked at
            if self._body_left > MAX_BODY:
                raise _Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body larger than {MAX_BODY} bytes")
            if self._body_left:
                self.rfile.read(self._body_left)
                self._body_left = 0
            app.page_closed()
            self._send(204, b"", "text/plain")
