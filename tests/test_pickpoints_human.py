"""``human``: the click web app — its HTTP interface with urllib, and end to end in a headless Chromium."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np
import pytest
from pickpoint_scenes import render

from bedtask.errors import ConfigError
from bedtask.pickpoints import STRATEGIES, make_strategy
from bedtask.pickpoints.webclick import ClickRequest, ClickServer
from bedtask.types import Side

OBS = render(Side.BOTTOM, flaps=[(-0.2, 0.15, -0.2, 0.1, 0.05)])


@pytest.fixture
def human():
    strategy = make_strategy("human", {"timeout": 20.0, "announce": False})
    yield strategy
    strategy.close()


def at(url: str, path: str) -> str:
    """``path`` on the server whose page is at ``url`` (with its token), with that token."""
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}/{path}{'&' if '?' in path else '?'}{parts.query}"


def get(url: str):
    with urllib.request.urlopen(url, timeout=10) as r:
        body = r.read()
        return r.status, (json.loads(body) if r.headers.get_content_type() == "application/json" else body)


def post(url: str, body, raw: bytes | None = None):
    data = raw if raw is not None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            text = r.read()
            return r.status, json.loads(text) if text else None
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def wait_for(cond, timeout: float = 5.0, step: float = 0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(step)
    return cond()


def settle(strategy, timeout: float = 5.0):
    """Poll until the answer is not pending; the final answer."""
    return wait_for(lambda: (lambda r: r if r.status != "pending" else None)(strategy.poll()), timeout) \
        or strategy.poll()


# -- the HTTP interface, no browser ------------------------------------------------------------------------


def test_registered_and_binds_localhost_on_a_free_port(human):
    assert "human" in STRATEGIES and human.name == "human"
    url = human.serve()
    assert url.startswith("http://127.0.0.1:") and human.server._httpd.server_address[0] == "127.0.0.1"
    assert urlsplit(url).port > 0 and parse_qs(urlsplit(url).query)["token"] == [human.server.token]


def test_a_click_becomes_the_pick_point(human):
    human.reset(seed=0)
    human.start(OBS, "bottom")
    assert human.poll().status == "pending"
    url = human.server.url
    status, page = get(url)
    assert status == 200 and b"bedtask" in page and b"/api/click" in page
    _, state = get(at(url, "api/state"))
    req = state["request"]
    assert (req["side"], req["attempt"], req["max_attempts"], req["width"], req["height"]) == \
        ("bottom", 1, 4, 640, 480)
    assert req["prompt"] == "click the blanket corner to grasp" and req["images"] == ["depth"]
    _, png = get(at(url, f"api/image/{req['id']}/depth.png"))
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)
    assert post(at(url, "api/click"), {"request_id": req["id"], "u": 401, "v": 299})[0] == 200
    r = human.poll()
    assert r.ok and (r.point.u, r.point.v) == (401, 299)
    assert r.info["request_id"] == req["id"] and r.info["image"] == "depth" and r.info["wait_s"] >= 0
    assert get(at(url, "api/state"))[1]["request"] is None  # answered: the page goes idle


@pytest.mark.parametrize("body, message", [
    ({"u": 640, "v": 10}, "pixel (640, 10) lies outside the 640x480 image"),
    ({"u": -1, "v": 10}, "lies outside"),
    ({"u": 10, "v": 480}, "lies outside"),
    ({"u": "10", "v": 10}, "u must be a finite number"),
    ({"u": 10, "v": None}, "v must be a finite number"),
    ({"u": True, "v": 10}, "u must be a finite number"),
])
def test_clicks_outside_the_image_or_malformed_are_400(human, body, message):
    human.start(OBS, "bottom")
    url, rid = human.server.url, human.server.current.id
    status, reply = post(at(url, "api/click"), {"request_id": rid, **body})
    assert status == 400 and message in reply["error"]
    assert human.poll().status == "pending"  # the request stays open for a good click


def test_bodies_that_are_not_json_objects_are_400(human):
    human.start(OBS, "bottom")
    url = human.server.url
    status, reply = post(at(url, "api/click"), None, raw=b"u=1&v=2")
    assert status == 400 and "not JSON" in reply["error"]
    status, reply = post(at(url, "api/click"), [1, 2])
    assert status == 400 and "JSON object" in reply["error"]
    status, reply = post(at(url, "api/click"), {"u": 1, "v": 2})
    assert status == 400 and "request_id" in reply["error"]


def test_a_foreign_or_stale_request_id_is_409(human):
    human.start(OBS, "bottom")
    url, first = human.server.url, human.server.current.id
    status, reply = post(at(url, "api/click"), {"request_id": "0123456789abcdef", "u": 5, "v": 5})
    assert status == 409 and f"the current request is {first}" in reply["error"]
    assert post(at(url, "api/click"), {"request_id": first, "u": 5, "v": 5})[0] == 200
    status, reply = post(at(url, "api/click"), {"request_id": first, "u": 6, "v": 6})
    assert status == 409 and "already answered" in reply["error"]
    assert human.poll().point.u == 5
    human.start(OBS, "bottom")  # the next attempt: the old id stays refused
    status, reply = post(at(url, "api/click"), {"request_id": first, "u": 7, "v": 7})
    assert status == 409 and reply["current"] == human.server.current.id
    assert human.poll().status == "pending"


def test_timeout_gives_none_and_withdraws_the_request():
    with make_strategy("human", {"timeout": 0.3, "announce": False}) as human:
        human.start(OBS, "bottom")
        rid = human.server.current.id
        r = settle(human)
        assert r.status == "none" and r.reason == "no click within 0.3 s" and r.info["request_id"] == rid
        assert human.server.current is None
        assert post(at(human.server.url, "api/click"), {"request_id": rid, "u": 1, "v": 1})[0] == 409


def test_cancel_withdraws_the_request(human):
    human.start(OBS, "bottom")
    url, rid = human.server.url, human.server.current.id
    human.cancel()
    assert get(at(url, "api/state"))[1]["request"] is None
    assert get(at(url, "api/state"))[1]["version"] == 2
    status, reply = post(at(url, "api/click"), {"request_id": rid, "u": 1, "v": 1})
    assert status == 409 and "no open request" in reply["error"]
    with pytest.raises(urllib.error.HTTPError) as info:
        get(at(url, f"api/image/{rid}/depth.png"))
    assert info.value.code == 404
    assert human.poll().reason == "poll() before start()"


def test_a_closed_page_fails_the_attempt():
    with make_strategy("human", {"close_grace": 0.2, "announce": False}) as human:
        human.start(OBS, "bottom")
        url = human.server.url
        get(at(url, "api/state"))  # a page is open ...
        assert post(at(url, "api/closed"), None, raw=b"")[0] == 204  # ... and unloads (its beacon)
        get(at(url, "api/state"))  # a reload within the grace period keeps the attempt alive
        time.sleep(0.3)
        assert human.poll().status == "pending"
        post(at(url, "api/closed"), None, raw=b"")
        r = settle(human)
        assert r.status == "none" and r.reason == "the click page was closed"


def test_a_page_closed_during_a_long_poll_is_noticed():
    with make_strategy("human", {"close_grace": 0.1, "announce": False}) as human:
        human.start(OBS, "bottom")
        host, port = human.server._httpd.server_address[:2]
        version = get(at(human.server.url, "api/state"))[1]["version"]
        sock = socket.create_connection((host, port))
        sock.sendall(f"GET /api/state?after={version}&wait=20&token={human.server.token} HTTP/1.1\r\n"
                     f"Host: 127.0.0.1:{port}\r\n\r\n".encode())
        time.sleep(0.2)
        sock.close()  # the tab is closed while its poll is held
        r = settle(human, timeout=3)
        assert r.status == "none" and r.reason == "the click page was closed"


def test_a_page_that_stops_sending_heartbeats_fails_the_attempt():
    with make_strategy("human", {"heartbeat_timeout": 0.2, "announce": False}) as human:
        human.start(OBS, "bottom")
        get(at(human.server.url, "api/state"))
        r = settle(human)
        assert r.status == "none" and r.reason.startswith("the click page stopped responding")


def test_without_a_page_ever_opened_only_the_timeout_applies():
    with make_strategy("human", {"heartbeat_timeout": 0.1, "close_grace": 0.0, "timeout": 0.5,
                                 "announce": False}) as human:
        human.start(OBS, "bottom")
        time.sleep(0.25)
        assert human.poll().status == "pending"
        assert settle(human).reason == "no click within 0.5 s"


def test_a_long_poll_answers_when_a_request_is_published(human):
    url = human.serve()
    version = get(at(url, "api/state"))[1]["version"]
    got = {}

    def waiter():
        t = time.monotonic()
        got["state"] = get(at(url, f"api/state?after={version}&wait=10"))[1]
        got["dt"] = time.monotonic() - t

    th = threading.Thread(target=waiter)
    th.start()
    time.sleep(0.2)
    human.start(OBS, "top")
    th.join(5)
    assert got["state"]["request"]["side"] == "top" and got["dt"] < 2


@pytest.mark.parametrize("mutate, reason", [
    (lambda o: dataclasses.replace(o, depth=np.full_like(o.depth, np.nan)), "depth has NaN or infinite values"),
    (lambda o: dataclasses.replace(o, depth=np.zeros_like(o.depth)), "depth has no valid returns"),
    (lambda o: dataclasses.replace(o, depth=o.depth[:100]), "malformed observation: depth must be 480x640"),
    (lambda o: 42, "not an Observation: int"),
])
def test_bad_input_gives_a_reason_and_publishes_nothing(human, mutate, reason):
    human.start(mutate(OBS), "bottom")
    r = human.poll()
    assert r.status == "none" and r.reason.startswith(reason)
    assert human.server.current is None
    assert human.select(mutate(OBS), "bottom").reason.startswith(reason)


def test_bad_side(human):
    human.start(OBS, "")
    assert human.poll().reason.startswith("bad side")


def test_attempts_are_counted_per_side_and_rollout(human):
    human.reset(seed=1)
    seen = []
    for side in ("bottom", "bottom", "bottom", "top", "top"):
        human.start(OBS, side)
        seen.append((human.server.current.side, human.server.current.attempt, human.server.current.rollout))
    human.reset(seed=2)
    human.start(OBS, "top")
    seen.append((human.server.current.side, human.server.current.attempt, human.server.current.rollout))
    assert seen == [("bottom", 1, 1), ("bottom", 2, 1), ("bottom", 3, 1), ("top", 1, 1), ("top", 2, 1), ("top", 1, 2)]


def test_show_rgb_serves_both_images():
    with make_strategy("human", {"show_rgb": True, "announce": False}) as human:
        human.start(OBS, "bottom")
        req = human.server.current
        assert list(req.images) == ["depth", "rgb"]
        _, png = get(at(human.server.url, f"api/image/{req.id}/rgb.png"))
        rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(rgb, OBS.rgb)
        assert post(at(human.server.url, "api/click"), {"request_id": req.id, "u": 3, "v": 4, "image": "rgb"})[0] == 200
        assert human.poll().info["image"] == "rgb"


def test_synchronous_select_blocks_until_the_click(human):
    def person():
        req = wait_for(lambda: human.server.current if human.server.running else None)
        post(at(human.server.url, "api/click"), {"request_id": req.id, "u": 12.5, "v": 7})

    th = threading.Thread(target=person)
    th.start()
    r = human.select(OBS, "bottom")
    th.join(5)
    assert r.ok and (r.point.u, r.point.v) == (12.5, 7)


def test_unknown_paths_are_404(human):
    url = human.serve()
    for path in ("nothing", "api/image/abc/depth.png", "api/image/x"):
        with pytest.raises(urllib.error.HTTPError) as info:
            get(at(url, path))
        assert info.value.code == 404
    assert post(at(url, "api/nothing"), {})[0] == 404


@pytest.mark.parametrize("params, message", [
    ({"port": 70000}, "port must be 0..65535"),
    ({"timeout": -1}, "timeout must be a number in [0"),
    ({"heartbeat_timeout": 0}, "heartbeat_timeout must be a number in (0"),
    ({"depth_near": 0.5}, "give both depth_near and depth_far"),
    ({"depth_near": 1.0, "depth_far": 0.5}, "depth_far must be a number in (1"),
    ({"show_rgb": "yes"}, "show_rgb must be true or false"),
    ({"host": ""}, "host must be a host name"),
])
def test_bad_parameters_are_config_errors(params, message):
    with pytest.raises(ConfigError) as info:
        make_strategy("human", params)
    assert message in str(info.value)


def test_a_port_in_use_is_a_clear_reason():
    blocker = ClickServer()
    blocker.start()
    try:
        port = blocker._httpd.server_address[1]
        with make_strategy("human", {"port": port, "announce": False}) as human:
            human.start(OBS, "bottom")
            r = human.poll()
            assert r.status == "none" and r.reason.startswith(f"could not start the click server on 127.0.0.1:{port}")
    finally:
        blocker.stop()


def test_server_publish_withdraw_and_stop():
    srv = ClickServer()
    url = srv.start()
    assert srv.start() == url  # idempotent
    req = ClickRequest(images={"depth": b"png"}, width=4, height=3, side="top")
    srv.publish(req)
    assert srv.state()["request"]["id"] == req.id
    srv.withdraw("someone-else")
    assert srv.current is req
    srv.withdraw(req.id)
    assert srv.current is None
    srv.stop()
    srv.stop()
    assert not srv.running
    with pytest.raises(RuntimeError, match="not running"):
        _ = srv.url


# -- end to end in a real headless Chromium ----------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
SCREENSHOTS = Path(os.environ.get("BEDTASK_SCREENSHOTS", tempfile.gettempdir()))


@pytest.fixture(scope="module")
def browser():
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        pytest.skip("chromium / chromedriver are not installed (apt-get install chromium chromium-driver, "
                    "or run scripts/setup.sh --test)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_OFFLINE", "true")  # never let Selenium Manager try to download a browser
    profile = tempfile.mkdtemp(prefix="bedtask-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--window-size=1400,800"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(20)
    driver.set_script_timeout(20)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def open_request(browser, human):
    """Load (or keep) the page and wait until it shows the current request with its image loaded."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    rid = human.server.current.id
    if not browser.current_url.startswith(human.server.url):
        browser.get(human.server.url)
    wait = WebDriverWait(browser, 10)
    wait.until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-request") == rid)
    img = browser.find_element(By.CSS_SELECTOR, '.frame[data-kind="depth"] img')
    wait.until(lambda d: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", img))
    return img


def click_pixel(browser, img, u: int, v: int):
    """Click image pixel (u, v): the page shows it at native scale, offsets are from the element's centre."""
    from selenium.webdriver.common.action_chains import ActionChains

    w, h = img.size["width"], img.size["height"]
    assert (w, h) == (640, 480), "the page should show the image at its native pixel scale"
    ActionChains(browser).move_to_element_with_offset(img, u - w // 2, v - h // 2).perform()
    return lambda: ActionChains(browser).click().perform()


def test_browser_click_returns_that_pixel(browser):
    from selenium.webdriver.common.by import By

    with make_strategy("human", {"show_rgb": True, "announce": False}) as human:
        human.reset(seed=0)
        human.start(OBS, "bottom")
        human.start(OBS, "bottom")  # the second attempt on this side
        img = open_request(browser, human)
        status = browser.find_element(By.ID, "status").text
        assert "Side: bottom · attempt 2 of 4 · click the blanket corner to grasp" in status
        click = click_pixel(browser, img, 405, 300)
        assert browser.find_element(By.ID, "readout").text == "u 405, v 300"
        browser.save_screenshot(str(SCREENSHOTS / "bedtask_human_page.png"))
        click()
        r = settle(human)
        assert r.ok, r.reason
        assert (r.point.u, r.point.v) == (405, 300) and r.info["image"] == "depth"
        assert wait_for(lambda: "sent (405, 300)" in browser.find_element(By.ID, "message").text)
        browser.save_screenshot(str(SCREENSHOTS / "bedtask_human_page_sent.png"))


@pytest.mark.slow
def test_browser_page_stays_open_across_attempts(browser):
    from selenium.webdriver.common.by import By

    with make_strategy("human", {"announce": False}) as human:
        human.start(OBS, "bottom")
        img = open_request(browser, human)
        click_pixel(browser, img, 100, 200)()
        assert settle(human).point.as_int() == (100, 200)
        assert wait_for(lambda: "waiting for the robot" in browser.find_element(By.ID, "status").text)
        human.start(render(Side.TOP), "top")  # the page was not reloaded: it picks the request up itself
        img = open_request(browser, human)
        assert "Side: top · attempt 1 of 4" in browser.find_element(By.ID, "status").text
        click_pixel(browser, img, 639, 0)()
        assert settle(human).point.as_int() == (639, 0)


@pytest.mark.slow
def test_browser_stale_request_is_refused_and_timeout_gives_none(browser):
    from selenium.webdriver.common.by import By

    with make_strategy("human", {"timeout": 1.5, "announce": False}) as human:
        human.start(OBS, "bottom")
        stale = human.server.current.id
        human.start(OBS, "bottom")  # a newer request replaces it
        open_request(browser, human)
        status, reply = browser.execute_async_script("""
            const done = arguments[arguments.length - 1];
            fetch("/api/click" + location.search, {method: "POST", headers: {"Content-Type": "application/json"},
                                 body: JSON.stringify({request_id: arguments[0], u: 10, v: 10})})
              .then(async r => done([r.status, await r.json()]));""", stale)
        assert status == 409 and "is not the current request" in reply["error"]
        assert human.poll().status == "pending"
        r = settle(human, timeout=4)  # nobody clicks
        assert r.status == "none" and r.reason == "no click within 1.5 s"
        assert wait_for(lambda: "withdrawn" in browser.find_element(By.ID, "status").text)


def test_browser_closing_the_page_fails_the_attempt(browser):
    with make_strategy("human", {"close_grace": 0.3, "announce": False}) as human:
        human.start(OBS, "bottom")
        open_request(browser, human)
        assert human.poll().status == "pending"
        browser.get("about:blank")  # the person closes the page
        r = settle(human, timeout=5)
        assert r.status == "none" and r.reason == "the click page was closed"


def test_browser_another_origin_cannot_click(browser):
    """A page from another origin in the operator's browser (even one that knew the token) cannot click."""
    import http.server

    class Attacker(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            body = b"<!doctype html><title>attacker</title><p>nothing to see"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Attacker)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        with make_strategy("human", {"announce": False}) as human:
            human.start(OBS, "bottom")
            rid = human.server.current.id
            browser.get(f"http://localhost:{evil.server_address[1]}/")
            results = browser.execute_async_script("""
                const [url, rid, done] = arguments, body = JSON.stringify({request_id: rid, u: 1, v: 2});
                const tries = [
                  fetch(url, {method: "POST", mode: "no-cors", body: body}).then(() => "sent"),
                  fetch(url, {method: "POST", headers: {"Content-Type": "application/json"}, body: body})
                    .then(r => "read " + r.status),
                  fetch(url.replace("/api/click", "/api/state")).then(async r => "read " + await r.text()),
                ];
                Promise.all(tries.map(p => p.catch(e => "blocked: " + e))).then(done);""",
                at(human.server.url, "api/click"), rid)
            assert not any(r.startswith("read") for r in results), results  # nothing readable came back
            time.sleep(0.2)
            assert human.server.click_for(rid) is None and human.poll().status == "pending"
            assert post(at(human.server.url, "api/click"), {"request_id": rid, "u": 3, "v": 4})[0] == 200
            assert settle(human).point.as_int() == (3, 4)
    finally:
        evil.shutdown()
        evil.server_close()


@pytest.mark.slow
def test_browser_page_with_a_stale_token_says_so(browser):
    """A page left open while the server restarts (a new token) says what to do instead of failing silently."""
    from selenium.webdriver.common.by import By

    with make_strategy("human", {"announce": False}) as human:
        human.start(OBS, "bottom")
        open_request(browser, human)
        port = human.server._httpd.server_address[1]
    with make_strategy("human", {"port": port, "announce": False}) as human:
        human.start(OBS, "bottom")
        assert wait_for(lambda: "open the address bedtask printed" in browser.find_element(By.ID, "status").text,
                        timeout=8), browser.find_element(By.ID, "status").text
        assert human.server.last_seen is None  # its polls are refused: not a heartbeat
        open_request(browser, human)  # the new address works
