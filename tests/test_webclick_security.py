"""The ``human`` strategy's click server tested as an attacker would, over plain sockets and ``http.client``.

Each attack — a foreign Host (DNS rebinding), a foreign Origin (a cross-origin POST from another page), a
missing or wrong token, a silent or trickling client, a malformed request or body — must be refused with a 4xx
(or cut off, for a slow client), change nothing, print nothing on stderr, and leave the server serving the
operator: after each attack the operator's own request still succeeds.  Every attack but the ``Host`` ones
carries a good ``Host`` and every attack but the token ones the right token, so that each test checks one
defence alone.
"""

from __future__ import annotations

import http.client
import json
import select
import socket
import threading
import time

import pytest

from bedtask.pickpoints.clickhttp import MAX_BODY
from bedtask.pickpoints.webclick import ClickRequest, ClickServer

TIMEOUT = 0.4  # the server's client_timeout in these tests, seconds
W, H = 64, 48


@pytest.fixture
def srv():
    server = ClickServer(client_timeout=TIMEOUT)
    server.start()
    server.publish(ClickRequest(images={"depth": b"\x89PNG-depth"}, width=W, height=H, side="bottom"))
    yield server
    server.stop()


def port_of(server: ClickServer) -> int:
    return server._httpd.server_address[1]


def host_of(server: ClickServer) -> str:
    return f"127.0.0.1:{port_of(server)}"


def request(server: ClickServer, method: str, path: str, body: bytes | None = None, headers: dict | None = None,
            token: bool = True):
    """One request with ``http.client`` (its own Host unless ``headers`` names one); ``(status, headers, json)``."""
    if token:
        path += ("&" if "?" in path else "?") + f"token={server.token}"
    conn = http.client.HTTPConnection("127.0.0.1", port_of(server), timeout=5)
    try:
        hdrs = dict(headers or {})
        conn.putrequest(method, path, skip_host="Host" in hdrs, skip_accept_encoding=True)
        for name, value in hdrs.items():
            for v in value if isinstance(value, list) else [value]:
                conn.putheader(name, v)
        if body is not None and "Content-Length" not in hdrs:
            conn.putheader("Content-Length", str(len(body)))
        conn.endheaders(body)
        res = conn.getresponse()
        data = res.read()
        ctype = res.getheader("Content-Type", "")
        return res.status, res, json.loads(data) if ctype == "application/json" and data else data
    finally:
        conn.close()


def raw(server: ClickServer, data: bytes, timeout: float = 3.0) -> tuple[int | None, bytes]:
    """Send raw bytes, read until the server closes; ``(status or None, everything read)``."""
    with socket.create_connection(("127.0.0.1", port_of(server)), timeout=timeout) as sock:
        sock.sendall(data)
        got = b""
        try:
            while chunk := sock.recv(65536):
                got += chunk
        except ConnectionResetError:
            pass
    status = int(got.split(b" ", 2)[1]) if got.startswith(b"HTTP/1.") else None
    return status, got


def click(server: ClickServer, u=3, v=4, headers: dict | None = None, token: bool = True, body: bytes | None = None):
    rid = server.current.id if server.current else "none"
    data = body if body is not None else json.dumps({"request_id": rid, "u": u, "v": v}).encode()
    return request(server, "POST", "/api/click", data, {"Content-Type": "application/json", **(headers or {})},
                   token=token)


def operator_still_served(server: ClickServer) -> None:
    """The operator's page still works: its state, its image, and (last) its click."""
    rid = server.current.id
    status, _, state = request(server, "GET", "/api/state", headers={"Host": host_of(server)})
    assert status == 200 and state["request"]["id"] == rid
    status, _, page = request(server, "GET", "/", headers={"Host": f"localhost:{port_of(server)}"})
    assert status == 200 and b"/api/click" in page
    assert request(server, "GET", f"/api/image/{rid}/depth.png")[2] == b"\x89PNG-depth"
    assert server.click_for(rid) is None, "an attack was taken for a click"
    status, _, reply = click(server, 5, 6, headers={"Origin": f"http://{host_of(server)}"})
    assert status == 200 and reply["ok"], reply
    assert (server.click_for(rid).u, server.click_for(rid).v) == (5, 6)


def refused(status, reply, codes) -> None:
    assert status in codes, (status, reply)
    assert isinstance(reply, dict) and reply.get("error"), reply


@pytest.fixture
def quiet(capfd):
    """Nothing at all may reach stdout or stderr (no traceback, no request log)."""
    yield
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)


# -- Host: DNS rebinding ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("host", ["attacker.example:{port}", "attacker.example", "127.0.0.1:1",
                                  "localhost.attacker.example:{port}", "127.0.0.1:{port}.attacker.example",
                                  "127.0.0.2:{port}", "0.0.0.0:{port}", ""])
def test_a_foreign_host_is_refused(srv, quiet, host):
    status, _, reply = request(srv, "GET", "/api/state", headers={"Host": host.format(port=port_of(srv))})
    refused(status, reply, (400, 421))
    assert srv.current.id not in json.dumps(reply)  # the state is not read
    status, _, reply = click(srv, headers={"Host": host.format(port=port_of(srv))})
    refused(status, reply, (400, 421))
    assert srv.last_seen is None  # not even a heartbeat
    operator_still_served(srv)


def test_a_missing_or_doubled_host_is_refused(srv, quiet):
    token = srv.token
    status, got = raw(srv, f"GET /api/state?token={token} HTTP/1.0\r\n\r\n".encode())
    assert status == 400 and b"no Host" in got
    status, got = raw(srv, f"GET /api/state?token={token} HTTP/1.1\r\nHost: {host_of(srv)}\r\n"
                           f"Host: attacker.example\r\n\r\n".encode())
    assert status == 400 and srv.current.id.encode() not in got
    status, got = raw(srv, f"GET http://attacker.example/api/state?token={token} HTTP/1.1\r\n"
                           f"Host: {host_of(srv)}\r\n\r\n".encode())  # an absolute target names another host
    assert status == 400
    operator_still_served(srv)


# -- Origin: a cross-origin request from another page ----------------------------------------------------------


@pytest.mark.parametrize("headers", [
    {"Origin": "http://attacker.example"},
    {"Origin": "null"},
    {"Origin": "http://127.0.0.1:1"},
    {"Origin": "https://127.0.0.1:{port}"},
    {"Origin": ["http://127.0.0.1:{port}", "http://attacker.example"]},
    {"Sec-Fetch-Site": "cross-site"},
    {"Sec-Fetch-Site": "same-site"},
])
def test_a_foreign_origin_is_refused(srv, quiet, headers):
    port = port_of(srv)
    headers = {k: [x.format(port=port) for x in v] if isinstance(v, list) else v.format(port=port)
               for k, v in headers.items()}
    status, _, reply = click(srv, headers=headers)
    refused(status, reply, (400, 403))
    assert srv.click_for(srv.current.id) is None
    status, _, reply = request(srv, "POST", "/api/closed", b"", headers)
    refused(status, reply, (400, 403))
    assert srv.closed_at is None
    status, _, reply = request(srv, "GET", "/api/state", headers=headers)
    refused(status, reply, (400, 403))
    operator_still_served(srv)


def test_a_text_plain_post_is_refused(srv, quiet):
    """What a cross-origin form or ``no-cors`` fetch can send without a preflight is not a click."""
    status, _, reply = click(srv, headers={"Content-Type": "text/plain"})
    refused(status, reply, (415,))
    status, _, reply = click(srv, headers={"Content-Type": "application/x-www-form-urlencoded"},
                             body=b"request_id=x&u=1&v=2")
    refused(status, reply, (415,))
    operator_still_served(srv)


# -- the token ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method, path", [("GET", "/"), ("GET", "/api/state?after=0&wait=1"),
                                          ("GET", "/api/image/{rid}/depth.png"), ("POST", "/api/click"),
                                          ("POST", "/api/closed"), ("GET", "/nothing")])
@pytest.mark.parametrize("token", [None, "", "wrong", "{token}x", "{short}", "%C3%A9", "%FF"])
def test_a_missing_or_wrong_token_is_refused(srv, quiet, method, path, token):
    path = path.format(rid=srv.current.id)
    if token is not None:
        path += ("&" if "?" in path else "?") + "token=" + token.format(token=srv.token, short=srv.token[:-1])
    body = json.dumps({"request_id": srv.current.id, "u": 1, "v": 1}).encode() if method == "POST" else None
    status, _, reply = request(srv, method, path, body, {"Content-Type": "application/json"}, token=False)
    refused(status, reply, (403,))
    assert "token" in reply["error"]
    assert srv.last_seen is None and srv.closed_at is None and srv.click_for(srv.current.id) is None
    operator_still_served(srv)


def test_the_token_may_come_in_a_header_and_is_random(srv, quiet):
    status, _, state = request(srv, "GET", "/api/state", headers={"X-Bedtask-Token": srv.token}, token=False)
    assert status == 200 and state["request"]["id"] == srv.current.id
    for wrong in ("wrong", "\xe9" * 32, srv.token + " "):
        status, _, reply = request(srv, "GET", "/api/state", headers={"X-Bedtask-Token": wrong}, token=False)
        refused(status, reply, (403,))
    other = ClickServer()
    assert other.token != srv.token and len(srv.token) >= 32
    assert srv.url == f"http://{host_of(srv)}/?token={srv.token}"
    operator_still_served(srv)


# -- slow clients --------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_silent_client_is_cut_off_and_the_operator_served_meanwhile(srv, quiet):
    before = threading.active_count()
    silent = [socket.create_connection(("127.0.0.1", port_of(srv)), timeout=5) for _ in range(8)]
    try:
        time.sleep(0.05)
        t = time.monotonic()
        status, _, state = request(srv, "GET", "/api/state")  # served while they hold their connections
        assert status == 200 and state["request"] and time.monotonic() - t < TIMEOUT
        for sock in silent:
            assert sock.recv(100) == b""  # closed by the server, nothing said (it had asked nothing)
        assert time.monotonic() - t < TIMEOUT + 1.5
    finally:
        for sock in silent:
            sock.close()
    time.sleep(0.1)
    assert threading.active_count() <= before  # no thread is left holding them
    operator_still_served(srv)


@pytest.mark.parametrize("request_bytes", [
    b"GET /api/state?token={token} HTTP/1.1\r\nHost: {host}\r\nX-Slow: " + b"a" * 200,  # never-ending headers
    b"POST /api/click?token={token} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
    b"Content-Length: 300\r\n\r\n" + b" " * 200,  # a body that never ends
])
def test_a_trickling_client_is_cut_off_with_408(srv, quiet, request_bytes):
    data = request_bytes.replace(b"{token}", srv.token.encode()).replace(b"{host}", host_of(srv).encode())
    t = time.monotonic()
    with socket.create_connection(("127.0.0.1", port_of(srv)), timeout=5) as sock:
        answer = b""
        for i in range(0, len(data), 2):  # two bytes every 20 ms: every read gets data, the request never ends
            sock.sendall(data[i:i + 2])
            if select.select([sock], [], [], 0.02)[0]:
                break
            assert time.monotonic() - t < TIMEOUT + 1.5, "the trickling client was not cut off"
        while chunk := sock.recv(4096):
            answer += chunk
    assert answer.startswith(b"HTTP/1.1 408"), answer
    assert TIMEOUT - 0.05 < time.monotonic() - t < TIMEOUT + 1.5
    operator_still_served(srv)


@pytest.mark.slow
def test_a_long_poll_outlasts_the_client_timeout(srv, quiet):
    """The timeout bounds how long a client takes to *send*; the operator's held poll is not cut off."""
    version = srv.state()["version"]
    t = time.monotonic()
    status, _, state = request(srv, "GET", f"/api/state?after={version}&wait={3 * TIMEOUT}")
    assert status == 200 and state["version"] == version and time.monotonic() - t >= 3 * TIMEOUT - 0.05
    got = {}
    th = threading.Thread(target=lambda: got.update(r=request(srv, "GET", f"/api/state?after={version}&wait=5")))
    th.start()
    time.sleep(2 * TIMEOUT)
    srv.publish(ClickRequest(images={"depth": b"\x89PNG-depth"}, width=W, height=H, side="top"))
    th.join(5)
    assert got["r"][0] == 200 and got["r"][2]["request"]["side"] == "top"
    operator_still_served(srv)


def test_keep_alive_then_idle_is_closed(srv, quiet):
    """A kept-alive connection serves several requests, and is closed once idle for the timeout."""
    conn = http.client.HTTPConnection("127.0.0.1", port_of(srv), timeout=5)
    for _ in range(3):
        conn.request("GET", f"/api/state?token={srv.token}")
        assert conn.getresponse().read() and conn.sock is not None
    sock = conn.sock
    t = time.monotonic()
    assert sock.recv(10) == b"" and time.monotonic() - t < TIMEOUT + 1.0
    conn.close()
    operator_still_served(srv)


# -- malformed requests and bodies ---------------------------------------------------------------------------------


def _nested(depth: int) -> bytes:
    return b'{"request_id": "x", "u": ' + b"[" * depth + b"]" * depth + b', "v": 1}'


@pytest.mark.parametrize("body, status, message", [
    (b"u=1&v=2", 400, "not JSON"),
    (b"\xff\xfe{}", 400, "not JSON"),
    (b"[" * 3000 + b"]" * 1000, 400, "not JSON"),  # deep nesting, and unbalanced
    (b"[" * 2000 + b"]" * 2000, 400, None),  # deep nesting, balanced
    (_nested(1900), 400, None),
    (b'{"request_id": "{rid}", "u": NaN, "v": 1}', 400, "not JSON"),
    (b'{"request_id": "{rid}", "u": Infinity, "v": 1}', 400, "not JSON"),
    (b'{"request_id": "{rid}", "u": -Infinity, "v": 1}', 400, "not JSON"),
    (b'{"request_id": "{rid}", "u": 1e999, "v": 1}', 400, "u must be a finite number"),
    (b'{"request_id": "{rid}", "u": 1, "v": -1e999}', 400, "v must be a finite number"),
    (b'{"request_id": "{rid}", "u": 1' + b"0" * 400 + b', "v": 1}', 400, "u must be a finite number"),
    (b'{"request_id": "{rid}", "u": 1' + b"0" * 3000 + b', "v": 1}', 400, "u must be a finite number"),
    (b'{"request_id": "{rid}", "u": 1e300, "v": 1}', 400, "outside"),
    (b'{"request_id": "{rid}", "u": -0.5, "v": 1}', 400, "outside"),
    (b'{"request_id": "{rid}", "u": {"a": 1}, "v": 1}', 400, "u must be a finite number"),
    (b'{"request_id": "{rid}", "u": [1], "v": 1}', 400, "u must be a finite number"),
    (b'{"request_id": ["{rid}"], "u": 1, "v": 1}', 400, "request_id must be"),
    (b'{"request_id": "' + b"a" * 200 + b'", "u": 1, "v": 1}', 400, "request_id must be"),
    (b'"just a string"', 400, "JSON object"),
    (b"", 400, "JSON object"),
    (b"{} trailing", 400, "not JSON"),
    (b" " * (MAX_BODY + 1), 413, "larger than"),
    (b"x" * (40 * MAX_BODY), 413, "larger than"),
])
def test_a_malformed_body_is_a_4xx(srv, quiet, body, status, message):
    body = body.replace(b"{rid}", srv.current.id.encode())
    got, _, reply = click(srv, body=body)
    refused(got, reply, (status,))
    assert message is None or message in reply["error"], reply
    assert len(json.dumps(reply)) < 400  # a short error, not an echo of the body
    operator_still_served(srv)


@pytest.mark.parametrize("headers", [
    {"Content-Length": "abc"}, {"Content-Length": "-1"}, {"Content-Length": "+5"}, {"Content-Length": "1_0"},
    {"Content-Length": "1e3"}, {"Content-Length": "99999999999999999999"}, {"Content-Length": ["5", "5"]},
    {"Transfer-Encoding": "chunked"},
])
def test_a_malformed_content_length_is_a_4xx(srv, quiet, headers):
    got, _, reply = click(srv, body=b"{}", headers=headers)
    refused(got, reply, (400, 413))
    operator_still_served(srv)


@pytest.mark.parametrize("line", [
    b"garbage\r\n\r\n",
    b"GET /\r\n\r\n",  # HTTP/0.9
    b"GET / HTTP/1.1 extra\r\nHost: {host}\r\n\r\n",
    b"GET / HTTP/x.y\r\nHost: {host}\r\n\r\n",
    b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\nHost: {host}\r\n\r\n",
    b"GET /?token={token} HTTP/1.1\r\nHost: {host}\r\n" + b"".join(b"X-%d: 1\r\n" % i for i in range(150)) + b"\r\n",
    b"GET /?token={token} HTTP/1.1\r\nHost: {host}\r\nX-Long: " + b"a" * 70000 + b"\r\n\r\n",
    b"GET /?token={token} HTTP/1.1\r\nHost: {host}\r\n bad continuation\r\n\r\n",
    b"GET /api/state?token={token}&after=1e999 HTTP/1.1\r\nHost: {host}\r\n\r\n",
    b"GET /api/state?token={token}&after=" + b"9" * 5000 + b" HTTP/1.1\r\nHost: {host}\r\n\r\n",
    b"GET /api/state?token={token}&after=1&wait=nan HTTP/1.1\r\nHost: {host}\r\nContent-Length: 3\r\n\r\nabc",
    b"GET /api/state?token={token}" + b"&x=1" * 100 + b" HTTP/1.1\r\nHost: {host}\r\n\r\n",
    b"GET /api/state?token={token} HTTP/1.1\r\nHost: {host}\r\nOrigin: \xff\xfe\r\n\r\n",
    b"GET /api/image/%ff%00/../../etc.png?token={token} HTTP/1.1\r\nHost: {host}\r\n\r\n",
])
def test_a_malformed_request_is_a_4xx_with_a_status_line(srv, quiet, line):
    data = line.replace(b"{token}", srv.token.encode()).replace(b"{host}", host_of(srv).encode())
    status, got = raw(srv, data)
    assert status is not None and 400 <= status < 500, got[:300]
    assert srv.current.id.encode() not in got
    operator_still_served(srv)


@pytest.mark.parametrize("method, path, allow", [
    ("PUT", "/api/click", "POST"), ("DELETE", "/api/click", "POST"), ("OPTIONS", "/api/click", "POST"),
    ("PATCH", "/", "GET, HEAD"), ("FOO", "/api/state", "GET, HEAD"), ("GET", "/api/click", "POST"),
    ("POST", "/api/state", "GET, HEAD"), ("POST", "/", "GET, HEAD"), ("TRACE", "/", "GET, HEAD"),
])
def test_a_wrong_method_is_405(srv, quiet, method, path, allow):
    body = b"{}" if method in ("PUT", "POST", "PATCH") else None
    status, res, reply = request(srv, method, path, body, {"Content-Type": "application/json"})
    refused(status, reply, (405,))
    assert res.getheader("Allow") == allow
    operator_still_served(srv)


@pytest.mark.parametrize("path", ["/nothing", "/api", "/api/", "/api/state/x", "/api/image/abc/depth.png",
                                  "/api/image/x", "/static/click.html", "/../pyproject.toml", "/%2e%2e/"])
def test_an_unknown_path_is_404(srv, quiet, path):
    status, _, reply = request(srv, "GET", path)
    refused(status, reply, (404,))
    operator_still_served(srv)


def test_answers_say_how_to_treat_them(srv, quiet):
    status, res, _ = request(srv, "GET", "/")
    csp = res.getheader("Content-Security-Policy")
    assert status == 200 and "frame-ancestors 'none'" in csp and "connect-src 'self'" in csp
    assert res.getheader("X-Frame-Options") == "DENY" and res.getheader("Referrer-Policy") == "no-referrer"
    status, res, _ = request(srv, "GET", "/api/state")
    assert res.getheader("Cache-Control") == "no-store" and res.getheader("X-Content-Type-Options") == "nosniff"
    assert res.getheader("Access-Control-Allow-Origin") is None  # no page elsewhere may read the answers


def test_a_wildcard_bind_answers_ip_addresses_but_not_names():
    server = ClickServer("0.0.0.0", client_timeout=TIMEOUT)
    server.start()
    try:
        port = port_of(server)
        for host, ok in ((f"127.0.0.1:{port}", True), (f"192.0.2.7:{port}", True), (f"[::1]:{port}", True),
                         (f"localhost:{port}", True), (f"attacker.example:{port}", False),
                         (f"192.0.2.7:{port + 1}", False), ("192.0.2.7", False)):
            status, _, _ = request(server, "GET", "/api/state", headers={"Host": host})
            assert (status == 200) == ok, (host, status)
    finally:
        server.stop()


def test_bad_client_timeout():
    for bad in (0, -1, float("nan"), float("inf"), "5"):
        with pytest.raises(ValueError, match="client_timeout"):
            ClickServer(client_timeout=bad)


def test_a_stopped_server_serves_nothing_on_connections_it_had_open():
    server = ClickServer(client_timeout=5.0)
    server.start()
    conn = http.client.HTTPConnection("127.0.0.1", port_of(server), timeout=5)
    conn.request("GET", f"/api/state?token={server.token}")
    assert conn.getresponse().read()
    server.stop()
    with pytest.raises((http.client.RemoteDisconnected, ConnectionError)):
        conn.request("GET", f"/api/state?token={server.token}")
        conn.getresponse()
    conn.close()
