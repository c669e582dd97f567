"""A tiny local web app where a person clicks the pick point: the server behind the ``human`` strategy.

:class:`ClickServer` runs a standard-library ``ThreadingHTTPServer`` in a
background thread.  The task publishes a :class:`ClickRequest` (a unique id,
the images to show, the side and attempt); the page — open in any browser at
:attr:`ClickServer.url` — shows it, and the person's click comes back as
:class:`Click` for that request id.  Nothing but the standard library and
OpenCV (to encode PNGs) is used.  The page is ``static/click.html`` (plain
HTML/CSS/JS, no external resources).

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
* A random per-server **token** (:attr:`ClickServer.token`) must come with
  every request, as the ``token`` query parameter or the ``X-Bedtask-Token``
  header, else **403**.  It is part of :attr:`ClickServer.url` (the address to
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

Binds ``127.0.0.1`` by default: only this machine can reach it.  To let a
person click from another machine, bind ``0.0.0.0`` on a trusted network: the
token is then the only thing that keeps others out, and it travels unencrypted.
"""

from __future__ import annotations

import hmac
import io
import ipaddress
import json
import logging
import math
import re
import secrets
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from functools import cache
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from urllib.parse import parse_qs

import cv2
import numpy as np

from ..errors import clip

log = logging.getLogger(__name__)

#: Longest a long poll of ``/api/state`` is held, seconds.
MAX_WAIT = 25.0
#: Largest request body accepted, bytes.
MAX_BODY = 4096
#: Default seconds a client has to send a whole request (and an idle connection stays open).
CLIENT_TIMEOUT = 5.0
#: The header that may carry the token instead of the ``token`` query parameter.
TOKEN_HEADER = "X-Bedtask-Token"
#: Longest request id accepted in a click.
MAX_ID = 64

_WILDCARDS = ("0.0.0.0", "::", "")
_DIGITS = re.compile(r"[0-9]{1,10}")
#: The page's Content-Security-Policy: nothing but this server, no framing.
_PAGE_CSP = ("default-src 'none'; img-src 'self'; connect-src 'self'; style-src 'unsafe-inline'; "
             "script-src 'unsafe-inline'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


@cache
def page() -> bytes:
    """The click page, ``static/click.html``."""
    return files(__package__).joinpath("static", "click.html").read_bytes()


@dataclass
class ClickRequest:
    """What the page shows and asks: images (name -> PNG bytes) of ``width`` × ``height`` pixels, and the context.

    ``images`` maps ``"depth"`` (always first) and optionally ``"rgb"`` to encoded PNGs.
    """

    images: dict[str, bytes]
    width: int
    height: int
    side: str = ""
    attempt: int = 1
    max_attempts: int = 0
    robot: str = ""
    rollout: int = 0
    prompt: str = "click the blanket corner to grasp"
    id: str = field(default_factory=lambda: secrets.token_hex(8))
    created: float = field(default_factory=time.monotonic)

    def public(self) -> dict:
        """The JSON the page receives."""
        return {"id": self.id, "width": self.width, "height": self.height, "side": self.side,
                "attempt": self.attempt, "max_attempts": self.max_attempts, "robot": self.robot,
                "rollout": self.rollout, "prompt": self.prompt, "images": list(self.images)}


@dataclass(frozen=True)
class Click:
    """A person's click: pixel ``(u, v)`` on image ``image`` of request ``request_id``, at ``time`` (monotonic)."""

    request_id: str
    u: float
    v: float
    image: str
    time: float


def encode_png(rgb: np.ndarray) -> bytes:
    """An H×W×3 uint8 RGB image as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the image as PNG")
    return buf.tobytes()


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    app: ClickServer

    def handle_error(self, request, client_address) -> None:
        """Whatever a connection raised past the handler: a debug log line, not a traceback on stderr."""
        log.debug("click server: connection from %s failed", client_address, exc_info=True)


class _HTTPServer6(_HTTPServer):
    address_family = socket.AF_INET6


class ClickServer:
    """The click web app: publish a request, wait for its click.  Thread-safe.

    ``port=0`` picks a free port; :attr:`url` says where the page is once :meth:`start` ran, with the
    access :attr:`token` every request must carry.  ``client_timeout`` is how many seconds a client has
    to send each whole request.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, client_timeout: float = CLIENT_TIMEOUT,
                 token: str | None = None) -> None:
        if not (isinstance(client_timeout, int | float) and math.isfinite(client_timeout) and client_timeout > 0):
            raise ValueError(f"client_timeout must be a positive number of seconds, got {client_timeout!r}")
        self.host, self.port = host, port
        self.client_timeout = float(client_timeout)
        #: the per-server secret every request must carry (``?token=`` or the ``X-Bedtask-Token`` header)
        self.token = token or secrets.token_urlsafe(24)
        self._token_bytes = self.token.encode()
        self._cond = threading.Condition()
        self._request: ClickRequest | None = None
        self._clicks: dict[str, Click] = {}
        self._version = 0
        self._closing = False
        self._httpd: _HTTPServer | None = None
        self._thread: threading.Thread | None = None
        self._hosts: frozenset[str] = frozenset()
        self._any_ip = False
        #: monotonic time of the last heartbeat from a page (``None``: never seen)
        self.last_seen: float | None = None
        #: monotonic time of the last page-unload beacon (``None``: none)
        self.closed_at: float | None = None

    # -- lifecycle ----------------------------------------------------------------
    def start(self) -> str:
        """Bind and serve in a daemon thread (idempotent); returns :attr:`url`.  ``OSError`` if it cannot bind."""
        if self._httpd is not None:
            return self.url
        cls = _HTTPServer6 if ":" in self.host else _HTTPServer
        httpd = cls((self.host, self.port), _Handler)
        httpd.app = self
        self._hosts, self._any_ip = self._allowed_hosts(httpd.server_address[0], httpd.server_address[1])
        self._httpd = httpd
        self._closing = False
        self._thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        name=f"bedtask-click-{httpd.server_address[1]}", daemon=True)
        self._thread.start()
        return self.url

    @staticmethod
    def _allowed_hosts(host: str, port: int) -> tuple[frozenset[str], bool]:
        """The ``Host`` values this server answers (lower case, with the port), and whether any IP address is."""
        names = {"localhost"}
        wildcard = host in _WILDCARDS
        if wildcard:
            names |= {"127.0.0.1", "[::1]", socket.gethostname(), socket.getfqdn()}
        else:
            names.add(f"[{host}]" if ":" in host else host)
        hosts = {f"{n.lower()}:{port}" for n in names if n}
        if port == 80:
            hosts |= {n.lower() for n in names if n}
        return frozenset(hosts), wildcard

    def _host_allowed(self, host: str) -> bool:
        host = host.strip().lower()
        if host in self._hosts:
            return True
        if not self._any_ip:
            return False
        name, sep, port = host.rpartition(":")
        if not sep or port != str(self._httpd.server_address[1] if self._httpd else self.port):
            return False
        try:
            ipaddress.ip_address(name[1:-1] if name.startswith("[") and name.endswith("]") else name)
        except ValueError:
            return False
        return True

    def _token_ok(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode("utf-8", "replace"), self._token_bytes)

    @property
    def running(self) -> bool:
        """Whether the server is serving."""
        return self._httpd is not None

    @property
    def base_url(self) -> str:
        """The server's address without the token, e.g. ``http://127.0.0.1:8765/`` (API paths go after it)."""
        if self._httpd is None:
            raise RuntimeError("the click server is not running; call start() first")
        host, port = self._httpd.server_address[:2]
        if host in _WILDCARDS:
            host = "127.0.0.1"
        if ":" in str(host):
            host = f"[{host}]"
        return f"http://{host}:{port}/"

    @property
    def url(self) -> str:
        """The page's address to open, with the token: ``http://127.0.0.1:PORT/?token=...``."""
        return f"{self.base_url}?token={self.token}"

    def stop(self) -> None:
        """Stop serving and free the port (idempotent); held long polls are answered first."""
        httpd, self._httpd = self._httpd, None
        if httpd is None:
            return
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        httpd.shutdown()
        httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._thread = None

    # -- requests -----------------------------------------------------------------
    def publish(self, request: ClickRequest) -> str:
        """Make ``request`` the current one (replacing any other); returns its id."""
        with self._cond:
            self._request = request
            self._version += 1
            self._cond.notify_all()
        return request.id

    def withdraw(self, request_id: str | None = None) -> None:
        """Withdraw the current request (only if it is ``request_id``, when given)."""
        with self._cond:
            if self._request is not None and (request_id is None or self._request.id == request_id):
                self._request = None
                self._version += 1
                self._cond.notify_all()

    @property
    def current(self) -> ClickRequest | None:
        """The open request, if any."""
        with self._cond:
            return self._request

    def click_for(self, request_id: str) -> Click | None:
        """The click that answered ``request_id``, if it has come."""
        with self._cond:
            return self._clicks.get(request_id)

    def wait_click(self, request_id: str, timeout: float) -> Click | None:
        """Block up to ``timeout`` seconds for the click answering ``request_id``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while request_id not in self._clicks and not self._closing:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            return self._clicks.get(request_id)

    def state(self) -> dict:
        """What ``GET /api/state`` answers."""
        with self._cond:
            req = self._request
            return {"version": self._version, "request": req.public() if req else None}

    # -- called by the handler ------------------------------------------------------
    def _heartbeat(self) -> None:
        self.last_seen = time.monotonic()

    def _wait_state(self, after: int | None, wait: float, alive=lambda: True) -> dict | None:
        """The state, once it differs from version ``after`` or ``wait`` s passed; ``None`` if the page left.

        While the poll is held, the heartbeat is renewed every half second as long as ``alive()``
        says the page's connection is still open, so a page waiting in a long poll counts as open
        and a page closed during one is noticed within a second.
        """
        self._heartbeat()
        if after is not None and wait > 0:
            deadline = time.monotonic() + min(wait, MAX_WAIT)
            with self._cond:
                while self._version == after and not self._closing:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(min(left, 0.5))
                    if not alive():
                        self.closed_at = time.monotonic()  # like the unload beacon
                        return None
                    self._heartbeat()
        self._heartbeat()
        return self.state()

    def _image(self, request_id: str, kind: str) -> bytes | None:
        with self._cond:
            req = self._request
            if req is None or req.id != request_id:
                return None
            return req.images.get(kind)

    def _click(self, body: object) -> tuple[int, dict]:
        """Validate and record a click; ``(http status, json reply)``."""
        if not isinstance(body, dict):
            return 400, {"error": "the body must be a JSON object {request_id, u, v}"}
        rid = body.get("request_id")
        if not isinstance(rid, str) or not rid or len(rid) > MAX_ID:
            return 400, {"error": f"request_id must be a non-empty string of at most {MAX_ID} characters"}
        pixel = {}
        for name in ("u", "v"):
            val = body.get(name)
            try:
                ok = not isinstance(val, bool) and isinstance(val, int | float) and math.isfinite(val)
            except OverflowError:  # an integer too large for a float
                ok = False
            if not ok:
                return 400, {"error": f"{name} must be a finite number of pixels, got {_short(val)}"}
            pixel[name] = float(val)
        u, v = pixel["u"], pixel["v"]
        image = body.get("image", "depth")
        with self._cond:
            req = self._request
            if req is None or req.id != rid:
                if rid in self._clicks:
                    why = "it was already answered"
                elif req is None:
                    why = "there is no open request"
                else:
                    why = f"the current request is {req.id}"
                return 409, {"error": f"request {rid} is not the current request: {why}",
                             "current": req.id if req else None}
            if not (0 <= u <= req.width - 1 and 0 <= v <= req.height - 1):
                return 400, {"error": f"pixel ({u:g}, {v:g}) lies outside the {req.width}x{req.height} image"}
            if not isinstance(image, str) or image not in req.images:
                image = "depth"
            click = Click(rid, float(u), float(v), image, time.monotonic())
            self._clicks[rid] = click
            self._request = None
            self._version += 1
            self._cond.notify_all()
        return 200, {"ok": True, "request_id": rid, "u": click.u, "v": click.v}

    def _closed(self) -> None:
        self.closed_at = time.monotonic()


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

    def __init__(self, sock: socket.socket, handler: _Handler) -> None:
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


class _Handler(BaseHTTPRequestHandler):
    server: _HTTPServer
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
            if not self.raw_requestline or app._httpd is not self.server:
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
        if self.server.app._httpd is not self.server:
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
        if not app._host_allowed(host):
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
        if not app._token_ok(given if given is not None else header):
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
            state = app._wait_state(after, wait if math.isfinite(wait) else 0.0, self._peer_open)
            if state is None:
                self.close_connection = True
            else:
                self._json(200, state)
        elif path.startswith("/api/image/"):
            rest = path[len("/api/image/"):].split("/")
            if len(rest) != 2 or not rest[1].endswith(".png"):
                raise _Refused(HTTPStatus.NOT_FOUND, "no such image")
            png = app._image(rest[0], rest[1][:-4])
            if png is None:
                raise _Refused(HTTPStatus.NOT_FOUND, f"no image {_short(rest[1])} for request {_short(rest[0])} "
                                                     "(not the current request)")
            self._send(200, png, "image/png")
        else:  # /favicon.ico
            self._send(204, b"", "image/x-icon")

    def _post(self, path: str) -> None:
        app = self.server.app
        if path == "/api/click":
            status, reply = app._click(self._read_json())
            self._json(status, reply)
        else:  # /api/closed: the beacon's body (if any) is not looked at
            if self._body_left > MAX_BODY:
                raise _Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body larger than {MAX_BODY} bytes")
            if self._body_left:
                self.rfile.read(self._body_left)
                self._body_left = 0
            app._closed()
            self._send(204, b"", "text/plain")
