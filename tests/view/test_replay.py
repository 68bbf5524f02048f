"""``replay --view``'s source: a recorded run served step by step, its left eye from the run's video."""

from __future__ import annotations

import asyncio
import json
import threading

import aiohttp
import cv2
import numpy as np
import pytest

from ravencam.errors import InputError
from ravencam.pipeline.metrics import closed_loop_metrics
from ravencam.pipeline.runlog import read_run_log
from ravencam.view import ReplayRun, ViewServer
from ravencam.view.attach import serve_replay

TIMEOUT_S = 20


def _frame_of_video(path, i):
    cap = cv2.VideoCapture(str(path))
    for _ in range(i + 1):
        ok, img = cap.read()
        assert ok
    cap.release()
    return img


def test_each_step_shows_its_own_frame_and_line(recorded_run, settings):
    records, _ = read_run_log(recorded_run / "run.jsonl")
    run = ReplayRun(recorded_run / "run.jsonl", records, settings)
    assert run.images == "run.avi" and len(run) == 12
    for i in (0, 7, 11):
        got = cv2.imdecode(np.frombuffer(run.jpeg(i, "left"), np.uint8), cv2.IMREAD_COLOR)
        want = _frame_of_video(recorded_run / "run.avi", i)
        assert got.shape == want.shape
        assert np.abs(got.astype(int) - want.astype(int)).mean() < 3  # JPEG of that very frame
        others = [_frame_of_video(recorded_run / "run.avi", j) for j in (0, 7, 11) if j != i]
        assert all(
            np.abs(got.astype(int) - o.astype(int)).mean() > np.abs(got.astype(int) - want.astype(int)).mean()
            for o in others
        )
        assert run.at(i).state() == records[i]
    assert run.figures_at(11)["in_view_share"] == pytest.approx(
        closed_loop_metrics(records, settings)["in_view_share"]
    )
    run.close()


def test_without_the_video_a_recorded_frame_or_a_schematic(recorded_run, settings, tmp_path):
    log = tmp_path / "run.jsonl"
    log.write_bytes((recorded_run / "run.jsonl").read_bytes())
    (tmp_path / "step_0005.png").write_bytes((recorded_run / "step_0005.png").read_bytes())
    records, _ = read_run_log(log)
    run = ReplayRun(log, records, settings)
    assert run.images == "step frames where recorded"
    five = cv2.imdecode(np.frombuffer(run.jpeg(5, "left"), np.uint8), cv2.IMREAD_COLOR)
    png = cv2.imread(str(tmp_path / "step_0005.png"))
    other = cv2.imread(str(recorded_run / "step_0010.png"))
    assert five.shape == png.shape
    assert (
        np.abs(five.astype(int) - png.astype(int)).mean()
        < np.abs(five.astype(int) - other.astype(int)).mean()
    )
    four = cv2.imdecode(np.frombuffer(run.jpeg(4, "left"), np.uint8), cv2.IMREAD_COLOR)
    assert four.shape == (360, 640, 3)  # the schematic, at the view's width


def test_a_viewer_seeks_and_gets_that_step(recorded_run, settings):
    records, _ = read_run_log(recorded_run / "run.jsonl")

    async def run(server):
        origin = f"http://127.0.0.1:{server.port}"
        async with aiohttp.ClientSession() as s, s.ws_connect(f"{origin}/ws", origin=origin) as ws:
            hello = json.loads((await ws.receive()).data)
            assert hello["info"]["mode"] == "replay" and hello["steps"] == 12 and hello["controls"] is None
            for want in (0, 9, 3, 99):
                if want:
                    await ws.send_str(json.dumps({"type": "seek", "step": want}))
                while True:
                    msg = await asyncio.wait_for(ws.receive(), TIMEOUT_S)
                    if msg.type == aiohttp.WSMsgType.BINARY:
                        await ws.send_str(json.dumps({"type": "ack"}))
                        break
                    state = json.loads(msg.data)
                assert state["step"] == records[min(want, 11)] and state["version"] == min(want, 11)

    with ViewServer(ReplayRun(recorded_run / "run.jsonl", records, settings), port=0) as server:
        asyncio.run(run(server))


def test_serve_replay_prints_the_url_and_stops(recorded_run, settings):
    lines: list[str] = []
    done = threading.Event()
    done.set()  # serve, announce, return at once
    serve_replay(
        recorded_run / "run.jsonl", settings, "127.0.0.1:0", "replay-token", lines.append, until=done
    )
    assert lines[0].startswith("view: http://127.0.0.1:") and lines[0].endswith("/#token=replay-token")
    assert lines[1] == "view: 12 steps, left eye from run.avi; Ctrl-C to quit"


def test_serve_replay_of_a_missing_log_says_so(settings, tmp_path):
    with pytest.raises(InputError, match="run.jsonl: run log not found"):
        serve_replay(tmp_path / "run.jsonl", settings, None, None, print)
