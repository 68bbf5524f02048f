"""The live view's cost to the loop (issue 12): decisions per second with 0 and with 5 viewers connected.

The demo's loop (simulated arm on a pty, rendered scene, the renderer's ground truth) runs ``--steps``
steps with the view's hub attached and its server up, alternately with no viewer and with ``--viewers``
viewers connected over the WebSocket; the trials alternate so that a change in the machine's load hits
both. The viewers run in another process, as browsers do: each takes every frame it is offered and
acknowledges it at once, as the page does once the image is shown (the fastest viewer: the most work
for the server). Decisions per second = steps with a policy decision / the run's duration (first to last
frame). Target: with 5 viewers at most 10 % fewer than with none.

Then STOP: ``POST /api/stop`` during a run with autonomy on, ``--stops`` times (each followed by
``/api/resume``); the reply comes after the driver's stop path had the arm's acknowledgement, so its
round trip bounds the time from the click to a holding arm (target: 100 ms).

Also printed: the CPU the process's other threads use per step (the server's, the arm driver's, the
pty's), with and without viewers: the view's own cost, which a busy machine's noise does not blur.

Run: ``.venv/bin/python bench/view.py [--steps 80] [--trials 5] [--viewers 5] [--stops 5]``.
"""

from __future__ import annotations

import argparse
import asyncio
import http.client
import json
import statistics
import subprocess
import sys
import threading
import time

from ravencam.pipeline.controls import LoopControls
from ravencam.pipeline.demo import run_simulated
from ravencam.view import TOKEN_HEADER, ViewHub, ViewServer


async def _viewer(port: int, frames: list[int], k: int, ready: asyncio.Event, n: int) -> None:
    import aiohttp

    origin = f"http://127.0.0.1:{port}"
    async with aiohttp.ClientSession() as s, s.ws_connect(f"{origin}/ws", origin=origin) as ws:
        frames.append(0)
        if len(frames) == n:
            ready.set()
        async for msg in ws:
            if msg.type == aiohttp.WSMsgType.BINARY:
                frames[k] += 1
                await ws.send_str('{"type": "ack"}')


async def _viewers(port: int, n: int) -> None:
    frames: list[int] = []
    ready = asyncio.Event()
    tasks = [asyncio.ensure_future(_viewer(port, frames, k, ready, n)) for k in range(n)]
    await ready.wait()
    print("connected", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)  # until the bench says stop
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    print(json.dumps(frames), flush=True)


class _LoopCpu:
    """An observer timing the loop thread's own CPU (``time.thread_time`` from the first to the last step)."""

    def on_start(self, info) -> None:
        self.t0 = None

    def on_step(self, step, frame) -> None:
        self.t1 = time.thread_time()
        if self.t0 is None:
            self.t0, self.p0 = self.t1, time.process_time()
        self.p1 = time.process_time()

    def on_end(self, summary) -> None:
        pass


def _trial(steps: int, viewers: int) -> tuple[float, float, list[int]]:
    """Decisions per second, and the CPU of the process's other threads per step (ms), of one run."""
    hub = ViewHub()
    cpu = _LoopCpu()
    with ViewServer(hub, port=0) as server:
        child = None
        if viewers:
            child = subprocess.Popen(
                [sys.executable, __file__, "--serve-viewers", str(viewers), "--port", str(server.port)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert child.stdout.readline().strip() == "connected"
        run = run_simulated("transfer", steps=steps, observers=[hub, cpu])
        frames: list[int] = []
        if child is not None:
            out, _ = child.communicate("stop\n", timeout=60)
            frames = json.loads(out.strip().splitlines()[-1])
    decided = sum(1 for r in run.records if "decision" in r)
    duration_s = run.records[-1]["t_s"] - run.records[0]["t_s"]
    others_ms = 1000 * ((cpu.p1 - cpu.p0) - (cpu.t1 - cpu.t0)) / (steps - 1)
    LOOP_CPU_MS.append(1000 * (cpu.t1 - cpu.t0) / (steps - 1))
    return decided / duration_s, others_ms, frames


LOOP_CPU_MS: list[float] = []  # the loop thread's own CPU per step, every trial


def _post(port: int, path: str, token: str) -> float:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    t0 = time.perf_counter()
    conn.request("POST", path, "{}", {TOKEN_HEADER: token, "Content-Type": "application/json"})
    resp = conn.getresponse()
    resp.read()
    elapsed = time.perf_counter() - t0
    conn.close()
    assert resp.status == 200, resp.status
    return elapsed


def _stop_latency(stops: int) -> list[float]:
    hub = ViewHub()
    controls = LoopControls("on")
    with ViewServer(hub, port=0) as server:
        done = threading.Event()
        loop = threading.Thread(
            target=lambda: (
                run_simulated("displaced", steps=3000, controls=controls, observers=[hub]),
                done.set(),
            )
        )
        loop.start()
        while hub.latest() is None or hub.latest().version < 10:  # the run is under way, the arm linked
            time.sleep(0.05)
        rtts = []
        for _ in range(stops):
            rtts.append(_post(server.port, "/api/stop", server.token))
            time.sleep(0.3)
            _post(server.port, "/api/resume", server.token)
            time.sleep(0.3)
        controls.request_end()
        loop.join(timeout=60)
    return rtts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--viewers", type=int, default=5)
    ap.add_argument("--stops", type=int, default=5)
    ap.add_argument("--serve-viewers", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve_viewers:
        asyncio.run(_viewers(args.port, args.serve_viewers))
        return
    rates: dict[int, list[float]] = {0: [], args.viewers: []}
    others: dict[int, list[float]] = {0: [], args.viewers: []}
    print(
        f"demo loop, transfer, renderer ground truth, {args.steps} steps per trial, {args.trials} trials each"
    )
    for trial in range(args.trials):
        for n in (0, args.viewers):
            rate, other_ms, frames = _trial(args.steps, n)
            rates[n].append(rate)
            others[n].append(other_ms)
            shown = f", frames per viewer {frames}" if frames else ""
            print(
                f"trial {trial}  {n} viewers  {rate:6.2f} decisions/s  other threads' CPU {other_ms:5.2f} ms/step"
                f"{shown}",
                flush=True,
            )
    base, loaded = statistics.median(rates[0]), statistics.median(rates[args.viewers])
    print(
        f"median decisions/s: 0 viewers {base:.2f}, {args.viewers} viewers {loaded:.2f}; "
        f"ratio {loaded / base:.3f} (target ≥ 0.90)"
    )
    pairs = [b / a for a, b in zip(rates[0], rates[args.viewers])]
    print(
        f"per-trial ratios {', '.join(f'{r:.2f}' for r in pairs)}; the view's CPU in other threads: "
        f"{statistics.median(others[args.viewers]) - statistics.median(others[0]):.2f} ms per step with "
        f"{args.viewers} viewers (median {statistics.median(others[args.viewers]):.2f} against "
        f"{statistics.median(others[0]):.2f} ms with none: the arm driver and the pty); the loop thread's "
        f"own CPU: median {statistics.median(LOOP_CPU_MS):.1f} ms per step"
    )
    if args.stops:
        rtts = _stop_latency(args.stops)
        print(
            f"STOP round trip (click to the arm's ack) over {len(rtts)}: median {1000 * statistics.median(rtts):.1f} ms, "
            f"max {1000 * max(rtts):.1f} ms (target ≤ 100 ms)"
        )


if __name__ == "__main__":
    main()
