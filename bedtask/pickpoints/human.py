"""``human``: a person clicks the pick point on the depth image in a web page — the paper's supervisor.

    "We have humans select pick points via a click interface over a web-server
    application.  The human was only provided the usual depth image as input."
    (Seita et al., Section V-C)

How it works
------------

The strategy owns a :class:`~bedtask.pickpoints.webclick.ClickServer`, started
on the first request on ``host``:``port`` (default ``127.0.0.1`` and a free
port); its address, with the server's access token, is logged (and printed to
stderr with ``announce``).  Open it in a browser and leave the page open: it
follows the requests by itself.  Requests without the token, from another
origin or for another Host are refused (see :mod:`bedtask.pickpoints.clickhttp`).

* :meth:`HumanStrategy.start` publishes a request with a unique id: the
  colourised depth image (:func:`bedtask.imageio.colorize_depth`; also the RGB
  image with ``show_rgb``), the robot, rollout, side and attempt ("Side: bottom
  · attempt 2 of 4 · click the blanket corner to grasp"), and returns at once.
* :meth:`HumanStrategy.poll` answers ``pending`` until the click arrives, then
  ``found`` with the clicked pixel (``info``: ``request_id``, ``image`` clicked,
  ``wait_s``).  The :class:`~bedtask.behaviours.SelectPickPoint` behaviour stays
  ``RUNNING`` meanwhile, so the tree keeps ticking.
* It answers ``none`` — the attempt fails cleanly — when no click came within
  ``timeout`` seconds (``"no click within 300 s"``), when the page was closed
  (its unload beacon, or its connection dropped, and it did not come back within
  ``close_grace`` seconds: ``"the click page was closed"``), or when a page that
  was open stopped sending heartbeats for ``heartbeat_timeout`` seconds.  Until a
  page has been opened at all, only ``timeout`` applies.
* :meth:`HumanStrategy.cancel` withdraws the request (the page says so).
* :meth:`HumanStrategy.select` (synchronous use, outside a tree) publishes and
  blocks until one of the above.

Attempts are counted per side: a ``start`` on the same side as the previous one
is the next attempt, one on the other side is attempt 1; :meth:`reset` (each
rollout) starts the count again.  :meth:`HumanStrategy.close` stops the server.
"""

from __future__ import annotations

import logging
import sys
import time
import webbrowser

import numpy as np

from ..geometry import project
from ..imageio import colorize_depth
from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy
from .params import check_bool, check_int, check_number, flag, integer, number, text
from .webclick import ClickRequest, ClickServer, encode_png

log = logging.getLogger(__name__)


class HumanStrategy(PickPointStrategy):
    """A person's click on the depth image in a local web page (registered as ``human``).

    Parameters
    ----------
    host:
        address to bind (default ``127.0.0.1``: this machine only).
    port:
        TCP port; 0 picks a free one (default 0).  The URL is logged.
    timeout:
        seconds to wait for a click before the attempt fails; 0 waits forever (default 300).
    heartbeat_timeout:
        seconds without a heartbeat from an open page after which it counts as gone (default 15).
    close_grace:
        seconds a closed page has to come back (a reload) before the attempt fails (default 3).
    show_rgb:
        show the colour image beside the depth image (default false: the paper's supervisor saw depth only).
    max_attempts:
        attempts per side, for the page's "attempt 2 of 4" (default 4; 0 hides the "of N").
    prompt:
        the instruction shown (default "click the blanket corner to grasp").
    depth_near, depth_far:
        depth range in metres shown bright..dark in the depth view (default ``null``: the range in which
        the camera sees the bed top and 30 cm above it, for the most contrast on the bed).
    open_browser:
        open the page in the default browser when the server starts (default false).
    announce:
        print the page's address to stderr when the server starts (default true).
    """

    parallel_rollouts = False  # one person, one browser
    name = "human"
    PARAMS = {
        "host": text("127.0.0.1", "address to bind", non_empty=True),
        "port": integer(0, "TCP port; 0 picks a free one", hi=65535),
        "timeout": number(300.0, "seconds to wait for a click; 0 waits forever", lo=0.0),
        "heartbeat_timeout": number(15.0, "seconds without a heartbeat after which a page counts as gone",
                                    lo=0.0, lo_open=True),
        "close_grace": number(3.0, "seconds a closed page has to come back", lo=0.0),
        "show_rgb": flag(False, "show the colour image beside the depth image"),
        "max_attempts": integer(4, "attempts per side, for the page's 'attempt 2 of 4'"),
        "prompt": text("click the blanket corner to grasp", "the instruction shown"),
        "depth_near": number(None, "depth shown brightest, m (with depth_far; null: automatic)", lo=0.0,
                             nullable=True),
        "depth_far": number(None, "depth shown darkest, m (more than depth_near)", lo=0.0, lo_open=True,
                            nullable=True),
        "open_browser": flag(False, "open the page in the default browser when the server starts"),
        "announce": flag(True, "print the page's address to stderr when the server starts"),
    }
    needs_depth = True

    def __init__(self, host: str = "127.0.0.1", port: int = 0, timeout: float = 300.0,
                 heartbeat_timeout: float = 15.0, close_grace: float = 3.0, show_rgb: bool = False,
                 max_attempts: int = 4, prompt: str = "click the blanket corner to grasp",
                 depth_near: float | None = None, depth_far: float | None = None, open_browser: bool = False,
                 announce: bool = True) -> None:
        super().__init__()
        n = "human"
        if not isinstance(host, str) or not host:
            raise ValueError(f"human: host must be a host name or address, got {host!r}")
        self.host = host
        self.port = check_int(n, "port", port)
        if self.port > 65535:
            raise ValueError(f"human: port must be 0..65535, got {port!r}")
        self.timeout = check_number(n, "timeout", timeout, 0.0)
        self.heartbeat_timeout = check_number(n, "heartbeat_timeout", heartbeat_timeout, 0.0, lo_open=True)
        self.close_grace = check_number(n, "close_grace", close_grace, 0.0)
        self.show_rgb = check_bool(n, "show_rgb", show_rgb)
        self.max_attempts = check_int(n, "max_attempts", max_attempts)
        if not isinstance(prompt, str):
            raise ValueError(f"human: prompt must be text, got {prompt!r}")
        self.prompt = prompt
        if (depth_near is None) != (depth_far is None):
            raise ValueError("human: give both depth_near and depth_far, or neither (automatic range)")
        self.depth_near = None if depth_near is None else check_number(n, "depth_near", depth_near, 0.0)
        self.depth_far = None if depth_far is None else check_number(n, "depth_far", depth_far, self.depth_near,
                                                                    lo_open=True)
        self.open_browser = check_bool(n, "open_browser", open_browser)
        self.announce = check_bool(n, "announce", announce)
        self.server = ClickServer(host, self.port)
        self._request: ClickRequest | None = None
        self._t0 = 0.0
        self._rollout = 0
        self._side: Side | None = None
        self._attempt = 0

    # -- the server ---------------------------------------------------------------
    @property
    def url(self) -> str:
        """The page's address, with its token (starts the server if needed)."""
        self.serve()
        return self.server.url

    def serve(self) -> str:
        """Start the click server now (it otherwise starts on the first request); returns its URL."""
        if self.server.running:
            return self.server.url
        try:
            url = self.server.start()
        except OSError as exc:
            raise ValueError(f"could not start the click server on {self.host}:{self.port}: {exc}") from None
        log.info("human pick points: open %s", url)
        if self.announce:
            print(f"[bedtask] human pick-point interface: open {url} in a browser", file=sys.stderr, flush=True)
        if self.open_browser:
            webbrowser.open(url)
        return url

    def close(self) -> None:
        """Withdraw any request and stop the server (idempotent)."""
        self.cancel()
        self.server.stop()

    def __enter__(self) -> HumanStrategy:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- per rollout ----------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """A new rollout: withdraw any request, count attempts from 1 again."""
        self.cancel()
        self._rollout += 1
        self._side, self._attempt = None, 0

    # -- the asynchronous protocol ---------------------------------------------------
    def start(self, obs: Observation, side: Side | str) -> None:
        """Publish a click request for ``obs`` and return at once (bad input: the next poll says why)."""
        self.cancel()
        checked, refused = self.check_input(obs, side)
        self._result = refused if refused is not None else self._publish(obs, checked)

    def poll(self) -> PickPointResult:
        """``pending`` until the click, the timeout or the page's closing decides."""
        if self._result is not None:
            return self._result
        if self._request is None:
            return PickPointResult.none("poll() before start()")
        result = self._check()
        if result.status != "pending":
            self._finish(result)
        return result

    def cancel(self) -> None:
        """Withdraw the open request, if any."""
        if self._request is not None:
            self.server.withdraw(self._request.id)
        self._request = None
        self._result = None

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        """Synchronous use (input already checked by ``select``): publish, then block until the click
        (or timeout / closed page)."""
        problem = self._publish(obs, side)
        if problem is not None:
            return problem
        while True:
            result = self._check()
            if result.status != "pending":
                self._finish(result)
                return result
            self.server.wait_click(self._request.id, 0.2)

    # -- helpers ----------------------------------------------------------------------
    def _publish(self, obs: Observation, side: Side) -> PickPointResult | None:
        """Publish a request for checked input; a ``none`` result if the server cannot start."""
        try:
            self.serve()
            images = {"depth": encode_png(colorize_depth(obs.depth, *self.depth_range(obs)))}
            if self.show_rgb:
                images["rgb"] = encode_png(obs.rgb)
        except ValueError as exc:
            return PickPointResult.none(str(exc))
        self._attempt = self._attempt + 1 if side is self._side else 1
        self._side = side
        h, w = obs.depth.shape
        req = ClickRequest(images=images, width=w, height=h, side=side.value, attempt=self._attempt,
                           max_attempts=self.max_attempts, robot=str(obs.robot or ""), rollout=self._rollout,
                           prompt=self.prompt)
        self._request, self._t0 = req, time.monotonic()
        self.server.publish(req)
        log.info("human pick points: request %s (%s side, attempt %d) at %s", req.id, side.value, self._attempt,
                 self.server.base_url)
        return None

    def depth_range(self, obs: Observation) -> tuple[float, float]:
        """``(near, far)`` metres for the depth view: the parameters, or where the camera sees the bed top
        and the space 30 cm above it (the image's 1st-99th depth percentile if the bed is behind the camera)."""
        if self.depth_near is not None:
            return self.depth_near, self.depth_far
        corners = self.bed.top_corners
        box = np.concatenate([corners, corners + [0.0, 0.0, 0.30]])
        _, z = project(box, obs.intrinsics, obs.camera_pose)
        if np.all(z > 0):
            near, far = float(z.min()), float(z.max())
        else:
            valid = obs.depth[obs.depth > 0]
            near, far = (float(x) for x in np.percentile(valid, [1, 99]))
        pad = max(0.02, 0.05 * (far - near))
        return max(0.0, near - pad), far + pad

    def _check(self) -> PickPointResult:
        req, srv = self._request, self.server
        click = srv.click_for(req.id)
        now = time.monotonic()
        waited = now - self._t0
        if click is not None:
            return PickPointResult.found(click.u, click.v, request_id=req.id, image=click.image,
                                         wait_s=round(click.time - self._t0, 3))
        if self.timeout > 0 and waited > self.timeout:
            return PickPointResult.none(f"no click within {self.timeout:g} s", request_id=req.id)
        seen, closed = srv.last_seen, srv.closed_at
        if closed is not None and (seen is None or seen <= closed) and now - max(closed, self._t0) >= self.close_grace:
            return PickPointResult.none("the click page was closed", request_id=req.id)
        if seen is not None and now - seen > self.heartbeat_timeout and waited > self.heartbeat_timeout:
            return PickPointResult.none(f"the click page stopped responding (no heartbeat for {now - seen:.0f} s)",
                                        request_id=req.id)
        return PickPointResult.pending(f"waiting for a click at {srv.base_url}", request_id=req.id)

    def _finish(self, result: PickPointResult) -> None:
        if self._request is not None:
            self.server.withdraw(self._request.id)
        self._request = None
        self._result = result

    def __repr__(self) -> str:
        where = self.server.base_url if self.server.running else f"{self.host}:{self.port}"
        return f"HumanStrategy({where}, timeout={self.timeout:g}, show_rgb={self.show_rgb})"
