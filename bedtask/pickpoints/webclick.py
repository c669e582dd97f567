"""A tiny local web app where a person clicks the pick point: the server behind the ``human`` strategy.

:class:`ClickServer` runs a standard-library ``ThreadingHTTPServer`` in a
background thread.  The task publishes a :class:`ClickRequest` (a unique id,
the images to show, the side and attempt); the page — open in any browser at
:attr:`ClickServer.url` — shows it, and the person's click comes back as
:class:`Click` for that request id.  Nothing but the standard library and
OpenCV (to encode PNGs) is used.  The page is ``static/click.html`` (plain
HTML/CSS/JS, no external resources).

The HTTP side -- who may talk to the server (Host, Origin, the per-server token, deadlines and sizes) and its
interface -- is :mod:`bedtask.pickpoints.clickhttp`.

Binds ``127.0.0.1`` by default: only this machine can reach it.  To let a
person click from another machine, bind ``0.0.0.0`` on a trusted network: the
token is then the only thing that keeps others out, and it travels unencrypted.
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import clip
from .clickhttp import WILDCARDS, Access, ClickHandler, ClickHTTPServer, ClickHTTPServer6

#: Longest a long poll of ``/api/state`` is held, seconds.
MAX_WAIT = 25.0
#: Default seconds a client has to send a whole request (and an idle connection stays open).
CLIENT_TIMEOUT = 5.0
#: Longest request id accepted in a click.
MAX_ID = 64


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


class ClickServer:
    """The click web app: publish a request, wait for its click.  Thread-safe.

    ``port=0`` picks a free port; :attr:`url` says where the page is once :meth:`start` ran, with the
    access :attr:`token` every request must carry.  ``client_timeout`` is how many seconds a client has
    to send each whole request.
    """

    #: how often, in seconds, the serving thread looks whether :meth:`stop` was called (stop waits up to this long)
    poll_interval: float = 0.05

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, client_timeout: float = CLIENT_TIMEOUT,
                 token: str | None = None) -> None:
        if not (isinstance(client_timeout, int | float) and math.isfinite(client_timeout) and client_timeout > 0):
            raise ValueError(f"client_timeout must be a positive number of seconds, got {client_timeout!r}")
        self.host, self.port = host, port
        self.client_timeout = float(client_timeout)
        #: the per-server secret every request must carry (``?token=`` or the ``X-Bedtask-Token`` header)
        self.token = token or secrets.token_urlsafe(24)
        self._cond = threading.Condition()
        self._request: ClickRequest | None = None
        self._clicks: dict[str, Click] = {}
        self._version = 0
        self._closing = False
        self._httpd: ClickHTTPServer | None = None
        self._thread: threading.Thread | None = None
        #: who the running server answers (Host values, the token): set by :meth:`start`
        self.access: Access | None = None
        #: monotonic time of the last heartbeat from a page (``None``: never seen)
        self.last_seen: float | None = None
        #: monotonic time of the last page-unload beacon (``None``: none)
        self.closed_at: float | None = None

    # -- lifecycle ----------------------------------------------------------------
    def start(self) -> str:
        """Bind and serve in a daemon thread (idempotent); returns :attr:`url`.  ``OSError`` if it cannot bind."""
        if self._httpd is not None:
            return self.url
        cls = ClickHTTPServer6 if ":" in self.host else ClickHTTPServer
        httpd = cls((self.host, self.port), ClickHandler)
        httpd.app = self
        self.access = Access.of(httpd.server_address[0], httpd.server_address[1], self.token)
        self._httpd = httpd
        self._closing = False
        self._thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": self.poll_interval},
                                        name=f"bedtask-click-{httpd.server_address[1]}", daemon=True)
        self._thread.start()
        return self.url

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
        if host in WILDCARDS:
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
        httpd.stopped = True  # its connections answer nothing more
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

    # -- called by the HTTP handler (:class:`~bedtask.pickpoints.clickhttp.ClickHandler`) ---------------------
    def _heartbeat(self) -> None:
        self.last_seen = time.monotonic()

    def wait_state(self, after: int | None, wait: float, alive=lambda: True) -> dict | None:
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

    def image(self, request_id: str, kind: str) -> bytes | None:
        """The PNG image ``kind`` of request ``request_id`` while it is the current one, else ``None``."""
        with self._cond:
            req = self._request
            if req is None or req.id != request_id:
                return None
            return req.images.get(kind)

    def answer(self, body: object) -> tuple[int, dict]:
        """Validate and record a click (``POST /api/click``'s JSON ``body``); ``(http status, json reply)``."""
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
                return 400, {"error": f"{name} must be a finite number of pixels, got {clip(repr(val), 40)}"}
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

    def page_closed(self) -> None:
        """A page-unload beacon came (``POST /api/closed``)."""
        self.closed_at = time.monotonic()
