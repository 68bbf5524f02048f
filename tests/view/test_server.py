"""The view's server for real: aiohttp on a free port, real HTTP and WebSocket clients, real loop steps."""

from __future__ import annotations

import asyncio
import http.client
import json
import logging

import aiohttp
import cv2
import numpy as np
import pytest

from ravencam.errors import ConfigError
from ravencam.view import TOKEN_HEADER, ViewHub, ViewServer

RECEIVE_TIMEOUT_S = (
    20  # a bound for a failing test, not a wait: every receive returns as soon as data is there
)


@pytest.fixture
def live(settings, feeder_of):
    """A hub fed by the loop (3 steps done; its controls come with the start info), a server on a free port."""
    hub = ViewHub(settings)
    feeder = feeder_of(hub)
    feeder.step(3)
    with ViewServer(hub, port=0) as server:
        yield server, feeder


def raw_get(server, path: str, headers: dict | None = None) -> tuple[int, bytes]:
    """A GET with the path sent exactly as given (clients normalise ``..`` away; attackers do not)."""
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=RECEIVE_TIMEOUT_S)
    conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
    conn.putheader("Host", (headers or {}).pop("Host", f"127.0.0.1:{server.port}"))
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    conn.endheaders()
    resp = conn.getresponse()
    body = resp.read()
    conn.close()
    return resp.status, body


def post(server, path: str, body: dict, token: str | None, origin: str | None = None) -> tuple[int, dict]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=RECEIVE_TIMEOUT_S)
    headers = {"Content-Type": "application/json"}
    if token is not None:
        headers[TOKEN_HEADER] = token
    if origin is not None:
        headers["Origin"] = origin
    conn.request("POST", path, json.dumps(body), headers)
    resp = conn.getresponse()
    out = json.loads(resp.read() or b"{}")
    conn.close()
    return resp.status, out


def test_the_page_and_its_assets_are_served(live):
    server, _ = live
    status, body = raw_get(server, "/")
    assert status == 200 and b"<title>ravencam view</title>" in body
    for name in ("view.js", "view.css"):
        status, body = raw_get(server, f"/assets/{name}")
        assert status == 200 and body == (server._assets[name])


@pytest.mark.parametrize(
    "path",
    [
        "/../../etc/passwd",
        "/assets/../../etc/passwd",
        "/assets/..%2f..%2fetc%2fpasswd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/assets/%2e%2e%2fserver.py",
        "/assets/../server.py",
        "/static/index.html",
        "/assets/index.html",
        "/assets/view.js/../../hub.py",
        "//etc/passwd",
        "/assets//etc/passwd",
    ],
)
def test_no_path_reaches_the_file_system(live, path):
    server, _ = live
    status, body = raw_get(server, path)
    assert status == 404, (path, status)
    assert b"root:" not in body and b"import" not in body


def test_a_get_changes_nothing(live):
    server, feeder = live
    for path in ("/api/autonomy?autonomy=on", "/api/stop"):
        status, _ = raw_get(server, path)
        assert status == 405
    assert feeder.loop.autonomy == "shadow"


def test_controls_need_the_token_and_a_wrong_one_is_logged(live, caplog):
    server, feeder = live
    caplog.set_level(logging.WARNING, logger="ravencam.view")
    assert post(server, "/api/autonomy", {"autonomy": "on"}, None)[0] == 403
    status, reply = post(server, "/api/autonomy", {"autonomy": "on"}, "not-the-token")
    assert status == 403 and reply["error"] == f"wrong or missing token in {TOKEN_HEADER}"
    assert feeder.loop.autonomy == "shadow"
    assert server.refused == 2
    assert "refused POST /api/autonomy from 127.0.0.1: wrong or missing token" in caplog.text
    assert post(server, "/api/autonomy", {"autonomy": "on"}, server.token) == (200, {"autonomy": "on"})
    assert feeder.loop.autonomy == "on"
    feeder.step()
    assert feeder.loop.autonomy == "on"


def test_a_control_from_another_origin_is_refused_even_with_the_token(live):
    server, feeder = live
    status, reply = post(
        server, "/api/autonomy", {"autonomy": "on"}, server.token, origin="http://evil.example"
    )
    assert status == 403 and "origin 'http://evil.example' is not this view's" in reply["error"]
    assert feeder.loop.autonomy == "shadow"


def test_a_bad_autonomy_names_the_allowed_values(live):
    server, _ = live
    status, reply = post(server, "/api/autonomy", {"autonomy": "full"}, server.token)
    assert status == 400 and reply["error"] == "autonomy 'full': expected one of on, shadow, off"


def test_a_foreign_host_name_is_refused_on_loopback(live):
    server, _ = live
    status, body = raw_get(server, "/", {"Host": f"rebind.example:{server.port}"})
    assert status == 403 and b"DNS rebinding" in body
    assert raw_get(server, "/", {"Host": f"localhost:{server.port}"})[0] == 200


async def _ws_messages(ws, want_binary: int, ack: bool = True):
    """Text messages and binary frames until ``want_binary`` frames arrived (each acknowledged, as the
    page does once it has shown one)."""
    texts, frames = [], []
    while len(frames) < want_binary:
        msg = await asyncio.wait_for(ws.receive(), RECEIVE_TIMEOUT_S)
        if msg.type == aiohttp.WSMsgType.TEXT:
            texts.append(json.loads(msg.data))
        elif msg.type == aiohttp.WSMsgType.BINARY:
            frames.append(msg.data)
            if ack:
                await ws.send_str(json.dumps({"type": "ack"}))
        else:
            raise AssertionError(f"WebSocket ended: {msg}")
    return texts, frames


def _decode(jpeg: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def test_websocket_sends_the_state_and_the_annotated_frame(live):
    server, feeder = live

    async def run():
        origin = f"http://127.0.0.1:{server.port}"
        # a browser asks for permessage-deflate; the view declines (JPEG frames gain nothing from it)
        async with (
            aiohttp.ClientSession() as s,
            s.ws_connect(f"{origin}/ws", origin=origin, compress=15) as ws,
        ):
            assert ws.compress == 0
            texts, frames = await _ws_messages(ws, 1)
            hello = texts[0]
            assert hello["type"] == "hello" and hello["info"]["perception"] == "renderer ground truth"
            assert hello["info"]["mode"] == "live" and hello["needs_token"] is False
            state = texts[-1]
            assert state["type"] == "state" and state["step"]["index"] == 2 and state["version"] == 3
            assert state["controls"]["autonomy"] == "shadow"
            assert {"proposal", "decision", "detections", "latency_ms"} <= set(state["step"])
            left = _decode(frames[0])
            assert left.shape == (360, 640, 3) and left.std() > 10
            feeder.step(2)
            texts, frames = await _ws_messages(ws, 1)
            assert [t for t in texts if t["type"] == "state"][-1]["version"] > 3
            await ws.send_str(json.dumps({"type": "eye", "eye": "right"}))
            feeder.step()
            texts, frames = await _ws_messages(ws, 1)
            right = _decode(frames[-1])
            assert right.shape == left.shape and np.abs(right.astype(int) - left.astype(int)).mean() > 1

    asyncio.run(run())


def test_a_viewer_that_leaves_mid_frame_leaves_the_next_one_its_frame(live):
    """A page reloaded while its frame is being made (the encoder busy): the work for that step is shared
    by every viewer, and the one that left must not cancel it for the viewer that comes next, before the
    loop's next step (that one got no frame, ever: a view that stays blank)."""
    import threading
    import time

    server, _ = live
    busy = threading.Event()
    server._pool.submit(busy.wait, RECEIVE_TIMEOUT_S)  # the encoder thread, busy with another frame

    async def run():
        origin = f"http://127.0.0.1:{server.port}"
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(f"{origin}/ws", origin=origin) as first:
                assert json.loads((await first.receive()).data)["type"] == "hello"
                deadline = time.monotonic() + RECEIVE_TIMEOUT_S  # until its sender waits on step 3's work
                while not server._states and time.monotonic() < deadline:
                    await asyncio.sleep(0.01)
                assert server._states, "the first viewer never asked for step 3"
            busy.set()  # the first viewer has left; no loop step since
            async with s.ws_connect(f"{origin}/ws", origin=origin) as second:
                texts, frames = await _ws_messages(second, 1)
                assert [t["version"] for t in texts if t["type"] == "state"] == [3] and frames

    asyncio.run(run())


def test_websocket_checks_its_origin(live, caplog):
    server, _ = live
    caplog.set_level(logging.WARNING, logger="ravencam.view")

    async def run():
        async with aiohttp.ClientSession() as s:
            for origin in ("http://evil.example", None):
                with pytest.raises(aiohttp.WSServerHandshakeError) as err:
                    await s.ws_connect(f"http://127.0.0.1:{server.port}/ws", origin=origin)
                assert err.value.status == 403

    asyncio.run(run())
    assert "WebSocket origin 'http://evil.example' is not this view's" in caplog.text


def test_a_slow_viewer_misses_steps_and_the_loop_goes_on(live):
    """A viewer that does not acknowledge its frame while the loop runs 40 steps: the loop finishes them
    (on_step never waits), and after its ack the viewer gets the newest step, not a backlog."""
    server, feeder = live

    async def run():
        origin = f"http://127.0.0.1:{server.port}"
        async with aiohttp.ClientSession() as s, s.ws_connect(f"{origin}/ws", origin=origin) as ws:
            texts, _ = await _ws_messages(ws, 1, ack=False)
            assert texts[-1]["version"] == 3
            await asyncio.to_thread(feeder.step, 40)  # the viewer is still busy with step 3's frame
            await ws.send_str(json.dumps({"type": "ack"}))
            texts, _ = await _ws_messages(ws, 1, ack=False)
            assert [t["version"] for t in texts if t["type"] == "state"] == [43]  # the newest; 39 were missed

    asyncio.run(run())


def test_non_loopback_needs_the_token_to_watch(settings, feeder_of, caplog):
    hub = ViewHub(settings)
    feeder_of(hub).step()
    caplog.set_level(logging.WARNING, logger="ravencam.view")
    with ViewServer(hub, host="0.0.0.0", port=0, token="a-long-enough-token") as server:
        assert server.url_with_token == f"http://127.0.0.1:{server.port}/#token=a-long-enough-token"
        assert raw_get(server, "/api/state")[0] == 403
        assert raw_get(server, "/api/state", {TOKEN_HEADER: "a-long-enough-token"})[0] == 200

        async def run():
            origin = f"http://127.0.0.1:{server.port}"
            async with aiohttp.ClientSession() as s:
                async with s.ws_connect(f"{origin}/ws", origin=origin) as ws:
                    hello = json.loads((await ws.receive()).data)
                    assert hello["needs_token"] is True
                    await ws.send_str(json.dumps({"type": "hello", "token": "wrong"}))
                    msg = await asyncio.wait_for(ws.receive(), RECEIVE_TIMEOUT_S)
                    assert msg.type == aiohttp.WSMsgType.CLOSE and msg.data == 4403
                async with s.ws_connect(f"{origin}/ws", origin=origin) as ws:
                    await ws.send_str(json.dumps({"type": "hello", "token": "a-long-enough-token"}))
                    texts, _frames = await _ws_messages(ws, 1)
                    assert texts[-1]["step"]["index"] == 0

        asyncio.run(run())
    assert "wrong or missing token in the WebSocket hello" in caplog.text


def test_a_short_token_and_a_busy_port_are_config_errors(settings, live):
    hub = ViewHub(settings)
    with pytest.raises(ConfigError, match="--view-token: a token needs at least 8 characters, got 3"):
        ViewServer(hub, token="abc")
    server, _ = live
    with pytest.raises(ConfigError, match=rf"--view 127.0.0.1:{server.port}: cannot serve there"):
        ViewServer(hub, port=server.port).start()


def test_stop_makes_the_loop_hold_until_resumed(live):
    server, feeder = live
    assert post(server, "/api/autonomy", {"autonomy": "on"}, server.token)[0] == 200
    assert raw_get(server, "/api/stop")[0] == 405 and feeder.controls.held is None
    status, reply = post(server, "/api/stop", {}, server.token)
    assert status == 200 and reply["stopped"] is True
    assert feeder.controls.held == "STOP requested"
    feeder.step()
    assert feeder.loop.autonomy == "on"
    step = json.loads(raw_get(server, "/api/state")[1])
    assert step["step"]["refused"] == "holding: STOP requested" and step["step"]["sent"] == ""
    assert step["controls"] == {"autonomy": "on", "held": "STOP requested"}
    assert post(server, "/api/resume", {}, server.token) == (200, {"resumed": True})
    assert feeder.controls.held is None


def test_a_run_without_controls_says_so(settings, feeder_of):
    hub = ViewHub(settings)
    hub.on_start({"perception": "renderer ground truth"})
    with ViewServer(hub, port=0) as server:
        for path in ("/api/stop", "/api/resume"):
            status, reply = post(server, path, {}, server.token)
            assert status == 409 and reply["error"] == "this run has no controls"


def test_closing_the_server_leaves_no_thread(settings, feeder_of):
    import threading

    before = set(threading.enumerate())
    hub = ViewHub(settings)
    feeder = feeder_of(hub)
    with ViewServer(hub, port=0) as server:
        feeder.step(2)
        assert post(server, "/api/stop", {}, server.token)[0] == 200  # runs in the event loop's executor
        assert raw_get(server, "/api/state")[0] == 200
    assert set(threading.enumerate()) - before == set()
