"""The view's web server (aiohttp, in a thread of its own): the page, a WebSocket, and two controls.

Routes (nothing else is served; no part of a request's path reaches the file system):

- ``GET /`` and ``GET /assets/{view.js,view.css}``: the page, from the package's data, read at start;
- ``GET /ws``: the WebSocket. The server sends a ``hello`` (mode, run info), then per step a ``state``
  text message (the step's run-log line, the run's figures, link counters, controls) followed by one
  binary message, the JPEG of the eye the viewer asked for. The viewer sends ``{"type": "hello",
  "token": …}``, ``{"type": "ack"}`` once it has shown a frame, ``{"type": "eye", "eye": "left" |
  "right"}`` and, in a replay, ``{"type": "seek", "step": i}``. A viewer gets the next frame after its
  ack, and then the newest step: a slow one misses the steps between, nothing queues for it;
- ``GET /api/state``: the newest state as JSON;
- ``POST /api/autonomy`` (``{"autonomy": "on" | "shadow" | "off"}``) and ``POST /api/stop``: the controls;
  ``POST /api/resume`` lifts a STOP (the loop holds after one until then).

Security: the default address is loopback. A token is made at start (or given); the printed URL carries
it in its fragment, which browsers never send. Every control is a POST with the token in the
``X-Ravencam-Token`` header (a header a cross-site form cannot set); a GET changes nothing. On a
non-loopback address the WebSocket and ``/api/state`` need the token too. The WebSocket's ``Origin`` must
be the page's own; on loopback the ``Host`` must be a loopback name (no DNS rebinding). A wrong token is a
403 and a warning in the ``ravencam.view`` log.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import json
import logging
import math
import threading
import time
from importlib import resources
from typing import Any, Self
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from ravencam.errors import ConfigError
from ravencam.view.address import DEFAULT_HOST, DEFAULT_PORT, is_loopback, new_token
from ravencam.view.frames import encode_jpeg

__all__ = ["AUTONOMY_VALUES", "TOKEN_HEADER", "ViewServer"]

log = logging.getLogger("ravencam.view")

TOKEN_HEADER = "X-Ravencam-Token"
AUTONOMY_VALUES = ("on", "shadow", "off")
ASSETS = {"view.js": "application/javascript", "view.css": "text/css"}
FIGURES_PERIOD_S = 0.5  # the run's figures and the link counters are refreshed at this pace
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")


def _read_assets() -> dict[str, bytes]:
    root = resources.files("ravencam.view") / "static"
    return {name: (root / name).read_bytes() for name in ("index.html", *ASSETS)}


def _dumps(obj: Any) -> str:
    return json.dumps(_clean(obj))


def _clean(obj: Any) -> Any:
    """Plain JSON: numpy values as lists and numbers, NaN and infinities as null (JSON has neither)."""
    tolist = getattr(obj, "tolist", None)
    if tolist is not None:
        obj = tolist()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    return str(obj)


class ViewServer:
    """Serves ``source`` (a :class:`~ravencam.view.hub.ViewHub`, or a
    :class:`~ravencam.view.replay.ReplayRun`) at ``http://host:port/``.

    Args:
        controls: the loop's controls (``autonomy`` settable, ``request_stop()``); default: the ones the
            loop's start info gave the hub; none: view only.
        token: the control token (default: a new one, printed with the URL).
        max_fps: at most this many frames per second to each viewer.
    """

    def __init__(
        self,
        source: Any,
        *,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        controls: Any = None,
        token: str | None = None,
        max_fps: float = 15.0,
    ) -> None:
        if token is not None and len(token) < 8:
            raise ConfigError(f"--view-token: a token needs at least 8 characters, got {len(token)}")
        self.source = source
        self.replay = hasattr(source, "records")
        self.host = host
        self.port = port
        self._controls = controls
        self.token = token or new_token()
        self.loopback = is_loopback(host)
        self.max_fps = max_fps
        self._assets = _read_assets()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._started = threading.Event()
        self._start_error: BaseException | None = None
        self._viewers: set[asyncio.Event] = set()
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="ravencam-view-encode")
        self._renders: dict[tuple[int, str], asyncio.Future] = {}
        self._states: dict[int, asyncio.Future] = {}
        self._aux: dict[str, Any] = {"figures": None, "link": None}
        self._last_message: tuple[Any, str] = (None, "")
        self.frames_sent = 0
        self.refused = 0

    @property
    def controls(self) -> Any:
        return self._controls if self._controls is not None else getattr(self.source, "controls", None)

    @controls.setter
    def controls(self, value: Any) -> None:
        self._controls = value

    # -- lifecycle --------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        shown = "127.0.0.1" if host in ("0.0.0.0", "[::]") else host
        return f"http://{shown}:{self.port}/"

    @property
    def url_with_token(self) -> str:
        return f"{self.url}#token={self.token}"

    def start(self) -> ViewServer:
        """Bind and serve in a background thread; returns once the port is open (port 0: a free one)."""
        self._thread = threading.Thread(target=self._serve, name="ravencam-view", daemon=True)
        self._thread.start()
        self._started.wait()
        if self._start_error is not None:
            self._thread.join()
            err = self._start_error
            raise ConfigError(f"--view {self.host}:{self.port}: cannot serve there ({err})") from err
        if not self.replay:
            self.source.add_listener(self._wake_threadsafe)
        return self

    def close(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is not None and thread is not None and thread.is_alive():
            asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(timeout=10)
            thread.join(timeout=10)
        self._pool.shutdown(wait=True)
        if self.replay:
            self.source.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._open())
        except OSError as err:
            self._start_error = err
            self._started.set()
            loop.close()
            return
        self._started.set()
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.run_until_complete(loop.shutdown_default_executor())  # the STOP calls' thread
            loop.close()

    async def _open(self) -> None:
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self._index)
        app.router.add_get("/assets/{name}", self._asset)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/state", self._state_api)
        app.router.add_post("/api/autonomy", self._autonomy)
        app.router.add_post("/api/stop", self._stop)
        app.router.add_post("/api/resume", self._resume)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        if self.port == 0:
            self.port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
        self._ticker = asyncio.ensure_future(self._tick())

    async def _shutdown(self) -> None:
        self._ticker.cancel()
        for ev in list(self._viewers):
            ev.set()
        if self._runner is not None:
            await self._runner.cleanup()
        asyncio.get_running_loop().call_soon(asyncio.get_running_loop().stop)

    # -- security ---------------------------------------------------------------------------------------
    def _token_ok(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def _refuse(self, request: web.Request, why: str) -> web.Response:
        self.refused += 1
        log.warning("view: refused %s %s from %s: %s", request.method, request.path, request.remote, why)
        return web.json_response({"error": why}, status=403)

    def _host_ok(self, request: web.Request) -> bool:
        if not self.loopback:
            return True  # reachable by any name; the token guards it
        try:
            name = urlsplit("//" + (request.host or "")).hostname
        except ValueError:
            return False
        return name in LOOPBACK_NAMES or name == self.host

    def _origin_ok(self, request: web.Request) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:
            return False
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and parts.netloc == request.host

    @web.middleware
    async def _guard(self, request: web.Request, handler):
        if not self._host_ok(request):
            return self._refuse(request, f"host {request.host!r} is not this view's (DNS rebinding?)")
        if request.method == "POST":
            if "Origin" in request.headers and not self._origin_ok(request):
                return self._refuse(request, f"origin {request.headers['Origin']!r} is not this view's")
            if not self._token_ok(request.headers.get(TOKEN_HEADER)):
                return self._refuse(request, f"wrong or missing token in {TOKEN_HEADER}")
        return await handler(request)

    # -- the page ---------------------------------------------------------------------------------------
    async def _index(self, request: web.Request) -> web.Response:
        return web.Response(
            body=self._assets["index.html"], content_type="text/html", charset="utf-8", headers=_NO_CACHE
        )

    async def _asset(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in ASSETS:  # a fixed list: the name never becomes a path
            raise web.HTTPNotFound()
        return web.Response(
            body=self._assets[name], content_type=ASSETS[name], charset="utf-8", headers=_NO_CACHE
        )

    # -- state and frames ------------------------------------------------------------------------------
    def _wake_threadsafe(self) -> None:
        """Called in the loop thread after each step: schedule the viewers' wake-up, nothing more."""
        loop = self._loop
        if self._viewers and loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._wake)
            except RuntimeError:  # the server is closing
                pass

    def _wake(self) -> None:
        for ev in self._viewers:
            ev.set()

    async def _tick(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if not self.replay:
                self._aux["figures"] = await loop.run_in_executor(self._pool, self.source.figures)
                counters = self.source.link_counters
                if counters is not None:
                    try:
                        self._aux["link"] = await loop.run_in_executor(self._pool, counters)
                    except Exception as err:  # noqa: BLE001 - a closed or dead driver: show why, keep serving
                        self._aux["link"] = {"error": str(err)}
            await asyncio.sleep(FIGURES_PERIOD_S)

    def _controls_json(self) -> dict[str, Any] | None:
        c = self.controls
        if c is None:
            return None
        out = {"autonomy": getattr(c, "autonomy", None)}
        for name in ("held",):
            if hasattr(c, name):
                value = getattr(c, name)
                out[name] = value() if callable(value) else value
        return out

    async def _shared(self, cache: dict, key: Any, fn) -> Any:
        """``fn()`` in the encoder thread, once per key however many viewers ask (only the newest kept)."""
        fut = cache.get(key)
        if fut is None or fut.cancelled():
            fut = asyncio.get_running_loop().run_in_executor(self._pool, fn)
            cache[key] = fut
            while len(cache) > 4:  # the newest few (two eyes of the last steps)
                del cache[next(iter(cache))]
        # shielded: a viewer that leaves (its sender cancelled) stops waiting, but the work goes on for
        # the viewers that share it; unshielded, the next page to ask before the loop's next step got
        # the cancelled work, and its sender ended: a blank view
        return await asyncio.shield(fut)

    async def _state_of(self, snap) -> dict[str, Any]:
        return await self._shared(self._states, snap.version, snap.state)

    async def _jpeg_of(self, snap, eye: str) -> bytes | None:
        if self.replay:
            return await self._shared(
                self._renders, (snap.version, eye), lambda: self.source.jpeg(snap.version, eye)
            )

        def render() -> bytes | None:
            img = snap.draw(eye)
            return None if img is None else encode_jpeg(img)

        return await self._shared(self._renders, (snap.version, eye), render)

    def _message(self, snap, line: dict[str, Any] | None) -> str:
        """The state message of ``snap``: made once and sent to every viewer until something in it changes."""
        controls = self._controls_json()
        key = (
            None if snap is None else snap.version,
            id(self._aux["figures"]),
            id(self._aux["link"]),
            repr(controls),
            line is None,
        )
        if self._last_message[0] == key:
            return self._last_message[1]
        text = self._make_message(snap, line, controls)
        self._last_message = (key, text)
        return text

    def _make_message(self, snap, line: dict[str, Any] | None, controls: dict[str, Any] | None) -> str:
        msg: dict[str, Any] = {
            "type": "state",
            "version": None if snap is None else snap.version,
            "step": line,
        }
        if self.replay:
            msg["figures"] = self.source.figures_at(snap.version) if snap is not None else None
            msg["running"] = False
        else:
            msg.update(
                figures=self._aux["figures"],
                link=self._aux["link"],
                running=self.source.running,
                summary=self.source.summary,
                info=self._info(),  # the loop's start info may come after a viewer connected
            )
        msg["controls"] = controls
        return _dumps(msg)

    def _info(self) -> dict[str, Any]:
        info = dict(self.source.info)
        info.setdefault("mode", "replay" if self.replay else "live")
        return info

    def _hello(self) -> str:
        return _dumps(
            {
                "type": "hello",
                "info": self._info(),
                "controls": self._controls_json(),
                "steps": len(self.source) if self.replay else None,
                "needs_token": not self.loopback,
            }
        )

    async def _state_api(self, request: web.Request) -> web.Response:
        if not self.loopback and not self._token_ok(request.headers.get(TOKEN_HEADER)):
            return self._refuse(request, f"wrong or missing token in {TOKEN_HEADER}")
        snap = self.source.at(len(self.source) - 1) if self.replay else self.source.latest()
        line = None if snap is None else await self._state_of(snap)
        return web.Response(text=self._message(snap, line), content_type="application/json")

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        if not self._origin_ok(request):
            return self._refuse(
                request, f"WebSocket origin {request.headers.get('Origin')!r} is not this view's"
            )
        # no permessage-deflate: the frames are JPEG already, and aiohttp sends a large compressed frame
        # from a shielded task of its own whose error, when the viewer goes away mid-frame, nobody
        # retrieves (asyncio then prints a traceback at shutdown)
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=64 * 1024, compress=False)
        await ws.prepare(request)
        wake = asyncio.Event()
        want: dict[str, Any] = {"eye": "left", "seek": None, "authorised": self.loopback, "ready": True}
        await ws.send_str(self._hello())
        self._viewers.add(wake)
        sender = asyncio.ensure_future(self._send_loop(ws, wake, want))
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                try:
                    cmd = json.loads(msg.data)
                except ValueError:
                    continue
                if not isinstance(cmd, dict):
                    continue
                kind = cmd.get("type")
                if kind == "hello" and not want["authorised"]:
                    if self._token_ok(cmd.get("token") if isinstance(cmd.get("token"), str) else None):
                        want["authorised"] = True
                    else:
                        self._refuse(request, "wrong or missing token in the WebSocket hello")
                        await ws.close(code=4403, message=b"wrong token")
                        break
                elif kind == "ack":  # the viewer has shown the last frame: it may have the next
                    want["ready"] = True
                elif kind == "eye" and cmd.get("eye") in ("left", "right"):
                    want["eye"] = cmd["eye"]
                elif kind == "seek" and self.replay and isinstance(cmd.get("step"), int):
                    want["seek"] = min(max(cmd["step"], 0), len(self.source) - 1)
                wake.set()
        finally:
            self._viewers.discard(wake)
            sender.cancel()
            try:
                await sender
            except (asyncio.CancelledError, ConnectionError):
                pass
        return ws

    async def _send_loop(self, ws: web.WebSocketResponse, wake: asyncio.Event, want: dict[str, Any]) -> None:
        sent: tuple[Any, str] | None = None
        period = 1.0 / self.max_fps
        if self.replay and want["seek"] is None:
            want["seek"] = 0
        wake.set()
        while not ws.closed:
            await wake.wait()
            wake.clear()
            if ws.closed:
                return
            if not (want["authorised"] and want["ready"]):
                continue
            t0 = time.monotonic()
            snap = self.source.at(want["seek"]) if self.replay else self.source.latest()
            key = (None if snap is None else snap.version, want["eye"])
            if key == sent and not self.replay:
                # nothing new; the controls may have changed: send the state alone
                await ws.send_str(self._message(snap, None if snap is None else await self._state_of(snap)))
                continue
            if key == sent:
                continue
            line = None if snap is None else await self._state_of(snap)
            jpeg = None if snap is None else await self._jpeg_of(snap, want["eye"])
            await ws.send_str(self._message(snap, line))
            if jpeg is not None:
                want["ready"] = False  # until the viewer acknowledges it: a slow one misses the steps between
                await ws.send_bytes(jpeg)
                self.frames_sent += 1
            sent = key
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))  # the per-viewer frame-rate cap

    # -- controls ---------------------------------------------------------------------------------------
    async def _body(self, request: web.Request) -> dict[str, Any]:
        try:
            body = await request.json()
        except ValueError as err:
            raise web.HTTPBadRequest(
                text=_dumps({"error": f"the body is not JSON ({err})"}), content_type="application/json"
            ) from err
        if not isinstance(body, dict):
            raise web.HTTPBadRequest(
                text=_dumps({"error": "the body must be a JSON object"}), content_type="application/json"
            )
        return body

    def _need_controls(self) -> None:
        if self.controls is None:
            what = "a replay" if self.replay else "this run"
            raise web.HTTPConflict(
                text=_dumps({"error": f"{what} has no controls"}), content_type="application/json"
            )

    async def _autonomy(self, request: web.Request) -> web.Response:
        self._need_controls()
        value = (await self._body(request)).get("autonomy")
        if value not in AUTONOMY_VALUES:
            return web.json_response(
                {"error": f"autonomy {value!r}: expected one of {', '.join(AUTONOMY_VALUES)}"}, status=400
            )
        setter = getattr(self.controls, "set_autonomy", None)
        if setter is not None:
            setter(value)
        else:
            self.controls.autonomy = value
        log.info("view: autonomy set to %s from %s", value, request.remote)
        self._wake()
        return web.json_response({"autonomy": value})

    async def _stop(self, request: web.Request) -> web.Response:
        self._need_controls()
        t0 = time.monotonic()
        # the driver's stop path writes to the port: in a thread, so the event loop keeps serving
        await asyncio.get_running_loop().run_in_executor(None, self.controls.request_stop)
        log.warning("view: STOP from %s", request.remote)
        self._wake()
        return web.json_response({"stopped": True, "took_ms": round(1000 * (time.monotonic() - t0), 3)})

    async def _resume(self, request: web.Request) -> web.Response:
        self._need_controls()
        resume = getattr(self.controls, "resume", None)
        if resume is None:
            raise web.HTTPConflict(
                text=_dumps({"error": "these controls cannot resume"}), content_type="application/json"
            )
        resume()
        log.info("view: resumed from %s", request.remote)
        self._wake()
        return web.json_response({"resumed": True})


_NO_CACHE = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'",
}
