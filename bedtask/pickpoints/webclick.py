"""A tiny local web app where a person clicks the pick point: the server behind the ``human`` strategy.

:class:`ClickServer` runs a standard-library ``ThreadingHTTPServer`` in a
background thread.  The task publishes a :class:`ClickRequest` (a unique id,
the images to show, the side and attempt); the page — open in any browser at
:attr:`ClickServer.url` — shows it, and the person's click comes back as
:class:`Click` for that request id.  Nothing but the standard library and
OpenCV (to encode PNGs) is used.

HTTP interface (all JSON unless noted; nothing is cached)
---------------------------------------------------------

``GET /``
    the page (HTML with inline CSS and JavaScript).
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
person click from another machine, bind ``0.0.0.0`` on a trusted network
(there is no authentication).
"""

from __future__ import annotations

import json
import logging
import secrets
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

log = logging.getLogger(__name__)

#: Longest a long poll of ``/api/state`` is held, seconds.
MAX_WAIT = 25.0
#: Largest request body accepted, bytes.
MAX_BODY = 4096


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


class ClickServer:
    """The click web app: publish a request, wait for its click.  Thread-safe.

    ``port=0`` picks a free port; :attr:`url` says where the page is once :meth:`start` ran.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host, self.port = host, port
        self._cond = threading.Condition()
        self._request: ClickRequest | None = None
        self._clicks: dict[str, Click] = {}
        self._version = 0
        self._closing = False
        self._httpd: _HTTPServer | None = None
        self._thread: threading.Thread | None = None
        #: monotonic time of the last heartbeat from a page (``None``: never seen)
        self.last_seen: float | None = None
        #: monotonic time of the last page-unload beacon (``None``: none)
        self.closed_at: float | None = None

    # -- lifecycle ----------------------------------------------------------------
    def start(self) -> str:
        """Bind and serve in a daemon thread (idempotent); returns :attr:`url`.  ``OSError`` if it cannot bind."""
        if self._httpd is not None:
            return self.url
        httpd = _HTTPServer((self.host, self.port), _Handler)
        httpd.app = self
        self._httpd = httpd
        self._closing = False
        self._thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        name=f"bedtask-click-{httpd.server_address[1]}", daemon=True)
        self._thread.start()
        return self.url

    @property
    def running(self) -> bool:
        """Whether the server is serving."""
        return self._httpd is not None

    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8765/``."""
        if self._httpd is None:
            raise RuntimeError("the click server is not running; call start() first")
        host, port = self._httpd.server_address[:2]
        if host in ("0.0.0.0", "::", ""):
            host = "127.0.0.1"
        if ":" in str(host):
            host = f"[{host}]"
        return f"http://{host}:{port}/"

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
        if not isinstance(rid, str) or not rid:
            return 400, {"error": "request_id must be a non-empty string"}
        u, v = body.get("u"), body.get("v")
        for name, val in (("u", u), ("v", v)):
            if isinstance(val, bool) or not isinstance(val, int | float) or not np.isfinite(val):
                return 400, {"error": f"{name} must be a finite number of pixels, got {val!r}"}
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


class _Handler(BaseHTTPRequestHandler):
    server: _HTTPServer
    protocol_version = "HTTP/1.1"
    server_version = "bedtask-click/1"

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - the base class's name
        log.debug("%s %s", self.address_string(), format % args)

    # -- replies ------------------------------------------------------------------
    def _send(self, status: int, body: bytes, ctype: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if self.command != "HEAD" and body:
            self.wfile.write(body)

    def _json(self, status: int, obj) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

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

    # -- routes ---------------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 - the http.server convention
        app = self.server.app
        parts = urlsplit(self.path)
        path = parts.path
        try:
            if path in ("/", "/index.html"):
                self._send(200, PAGE.encode(), "text/html; charset=utf-8")
            elif path == "/api/state":
                q = parse_qs(parts.query)
                try:
                    after = int(q["after"][0]) if "after" in q else None
                    wait = float(q.get("wait", ["0"])[0])
                except ValueError:
                    return self._error(400, "after must be an integer and wait a number of seconds")
                state = app._wait_state(after, wait if np.isfinite(wait) else 0.0, self._peer_open)
                if state is None:
                    self.close_connection = True
                else:
                    self._json(200, state)
            elif path.startswith("/api/image/"):
                rest = path[len("/api/image/"):].split("/")
                if len(rest) != 2 or not rest[1].endswith(".png"):
                    return self._error(404, "no such image")
                png = app._image(rest[0], rest[1][:-4])
                if png is None:
                    return self._error(404, f"no image {rest[1]!r} for request {rest[0]!r} (not the current request)")
                self._send(200, png, "image/png")
            elif path == "/favicon.ico":
                self._send(204, b"", "image/x-icon")
            else:
                self._error(404, f"no such page: {path}")
        except (BrokenPipeError, ConnectionResetError):  # the page went away mid-answer
            pass

    def do_HEAD(self) -> None:  # noqa: N802
        self.do_GET()

    def do_POST(self) -> None:  # noqa: N802
        app = self.server.app
        path = urlsplit(self.path).path
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            return self._error(400, "bad Content-Length")
        if length > MAX_BODY:
            return self._error(413, f"body larger than {MAX_BODY} bytes")
        raw = self.rfile.read(length) if length > 0 else b""
        try:
            if path == "/api/click":
                try:
                    body = json.loads(raw.decode("utf-8") or "null")
                except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                    return self._error(400, f"the body is not JSON: {exc}")
                status, reply = app._click(body)
                self._json(status, reply)
            elif path == "/api/closed":
                app._closed()
                self._send(204, b"", "text/plain")
            else:
                self._error(404, f"no such endpoint: {path}")
        except (BrokenPipeError, ConnectionResetError):
            pass


#: The page.  Plain HTML/CSS/JS, no external resources.
PAGE = r"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>bedtask · pick point</title>
<style>
  :root { --bg:#15181d; --panel:#20252c; --fg:#e8eaed; --dim:#9aa3ad; --accent:#ffcc33; --ok:#5fd38d; --bad:#ff6b6b; }
  * { box-sizing: border-box; }
  body { margin:0; background:var(--bg); color:var(--fg);
         font:15px/1.4 system-ui, -apple-system, "Segoe UI", sans-serif; }
  header { height:48px; padding:0 16px; background:var(--panel); border-bottom:1px solid #2c333c; display:flex;
           gap:16px; align-items:center; overflow:hidden; white-space:nowrap; }
  header h1 { font-size:16px; margin:0; font-weight:600; color:var(--dim); }
  #status { font-size:18px; font-weight:600; }
  #status.waiting { color:var(--dim); font-weight:400; }
  main { padding:16px; display:flex; gap:16px; flex-wrap:wrap; align-items:flex-start; }
  figure { margin:0; }
  figcaption { color:var(--dim); font-size:13px; height:20px; line-height:16px; }
  .frame { position:relative; display:inline-block; line-height:0; cursor:crosshair; outline:1px solid #39414b; }
  .frame img { display:block; max-width:calc(100vw - 40px); height:auto; image-rendering:pixelated;
               user-select:none; -webkit-user-drag:none; }
  .frame.idle { cursor:default; }
  .frame.idle img { opacity:.35; }
  .hair { position:absolute; pointer-events:none; background:var(--accent); opacity:.85; display:none; }
  .hair.h { left:0; right:0; height:1px; }
  .hair.v { top:0; bottom:0; width:1px; }
  .mark { position:absolute; pointer-events:none; width:18px; height:18px; margin:-9px 0 0 -9px;
          border:2px solid var(--ok); border-radius:50%; display:none; }
  footer { padding:0 16px 16px; color:var(--dim); font-size:13px; }
  #readout { font-variant-numeric: tabular-nums; }
  #message.bad { color:var(--bad); }
  #message.ok { color:var(--ok); }
</style>
</head>
<body>
<header>
  <h1>bedtask · pick point</h1>
  <div id="status" class="waiting">connecting…</div>
</header>
<main id="views"></main>
<footer><span id="readout">&nbsp;</span> &nbsp; <span id="message"></span></footer>
<script>
"use strict";
let version = -1, current = null, busy = false;
const views = document.getElementById("views");
const statusEl = document.getElementById("status");
const readout = document.getElementById("readout");
const message = document.getElementById("message");

function say(text, cls) { message.textContent = text; message.className = cls || ""; }

function describe(r) {
  const bits = [];
  if (r.robot) bits.push(r.robot.toUpperCase());
  if (r.rollout) bits.push("rollout " + r.rollout);
  if (r.side) bits.push("Side: " + r.side);
  bits.push("attempt " + r.attempt + (r.max_attempts ? " of " + r.max_attempts : ""));
  bits.push(r.prompt);
  return bits.join(" · ");
}

function pixelOf(ev, img) {
  const b = img.getBoundingClientRect();
  const w = current.width, h = current.height;
  let u = Math.floor((ev.clientX - b.left) * w / b.width);
  let v = Math.floor((ev.clientY - b.top) * h / b.height);
  return [Math.min(Math.max(u, 0), w - 1), Math.min(Math.max(v, 0), h - 1)];
}

function place(frame, u, v) {       // crosshair through the centre of pixel (u, v) on every view
  for (const f of views.querySelectorAll(".frame")) {
    const img = f.querySelector("img"), b = img.getBoundingClientRect();
    const x = (u + 0.5) * b.width / current.width, y = (v + 0.5) * b.height / current.height;
    const hh = f.querySelector(".h"), vv = f.querySelector(".v");
    hh.style.top = y + "px"; vv.style.left = x + "px";
    hh.style.display = vv.style.display = "block";
  }
}

function hideHair() { for (const el of views.querySelectorAll(".hair")) el.style.display = "none"; }

function mark(u, v) {
  for (const f of views.querySelectorAll(".frame")) {
    const img = f.querySelector("img"), b = img.getBoundingClientRect(), m = f.querySelector(".mark");
    m.style.left = ((u + 0.5) * b.width / current.width) + "px";
    m.style.top = ((v + 0.5) * b.height / current.height) + "px";
    m.style.display = "block";
  }
}

function build(r) {
  views.innerHTML = "";
  for (const kind of r.images) {
    const fig = document.createElement("figure");
    fig.innerHTML = '<figcaption>' + (kind === "depth" ? "depth image" : "colour image") + '</figcaption>' +
      '<div class="frame"><img alt="' + kind + ' image" draggable="false"><div class="hair h"></div>' +
      '<div class="hair v"></div><div class="mark"></div></div>';
    const frame = fig.querySelector(".frame"), img = fig.querySelector("img");
    frame.dataset.kind = kind;
    img.width = r.width; img.height = r.height;
    img.src = "/api/image/" + encodeURIComponent(r.id) + "/" + kind + ".png";
    img.addEventListener("mousemove", ev => {
      if (!current || busy) return;
      const [u, v] = pixelOf(ev, img);
      place(frame, u, v);
      readout.textContent = "u " + u + ", v " + v;
    });
    img.addEventListener("mouseleave", () => { hideHair(); readout.innerHTML = "&nbsp;"; });
    img.addEventListener("click", ev => { if (current && !busy) send(pixelOf(ev, img), kind); });
    views.appendChild(fig);
  }
}

async function send([u, v], kind) {
  busy = true;
  const id = current.id;
  mark(u, v);
  say("sending (" + u + ", " + v + ")…");
  try {
    const res = await fetch("/api/click", { method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ request_id: id, u: u, v: v, image: kind }) });
    const body = await res.json().catch(() => ({}));
    if (res.ok) {
      say("sent (" + u + ", " + v + ") · the robot takes it from here", "ok");
      document.body.dataset.lastClick = u + "," + v;
      idle("Pick point sent · waiting for the robot…");
    } else {
      say((body.error || ("error " + res.status)), "bad");
      busy = false;
    }
  } catch (e) { say("could not reach the robot: " + e, "bad"); busy = false; }
}

function idle(text) {
  current = null;
  document.body.dataset.request = "";
  hideHair();
  for (const f of views.querySelectorAll(".frame")) f.classList.add("idle");
  statusEl.textContent = text; statusEl.className = "waiting";
}

function show(state) {
  const r = state.request;
  if (!r) {
    if (current) { idle("Request withdrawn · waiting for the robot…"); say(""); }
    else if (!views.children.length || statusEl.textContent === "connecting…") {
      idle("Waiting for the robot to ask for a pick point…");
    }
    return;
  }
  if (current && current.id === r.id) return;
  current = r; busy = false;
  build(r);
  document.body.dataset.request = r.id;
  statusEl.textContent = describe(r); statusEl.className = "";
  say("");
  document.title = "bedtask · " + (r.side ? r.side + " · " : "") + "attempt " + r.attempt;
}

async function loop() {
  for (;;) {
    try {
      const res = await fetch("/api/state?after=" + version + "&wait=20", { cache: "no-store" });
      const state = await res.json();
      version = state.version;
      show(state);
    } catch (e) {
      statusEl.textContent = "Lost the connection to the robot · retrying…"; statusEl.className = "waiting";
      await new Promise(ok => setTimeout(ok, 1000));
    }
  }
}

window.addEventListener("pagehide", () => { navigator.sendBeacon("/api/closed", ""); });
loop();
</script>
</body>
</html>
"""
