"""The view in a real browser (headless Chromium) against ``ravencam demo|drive|replay … --view``.

``RAVENCAM_VIEW_SCREENSHOT=docs/img/view.png`` makes the demo test write the page's screenshot there too
(that is how docs/view.md's picture is made).
"""

from __future__ import annotations

import http.client
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from browser import (
    BOUND_S,
    ViewProcess,
    element_image,
    missing_browser,
    quit_chromium,
    start_chromium,
    text_of,
    wait_until,
)

from ravencam.config.settings import Settings
from ravencam.ibis.sim import ArmSimulator, PtyServer
from ravencam.sources.world import SimWorld

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def browser():
    why = missing_browser()
    if why:
        pytest.skip(why)
    driver = start_chromium()
    yield driver
    quit_chromium(driver)


def open_page(browser, url: str) -> None:
    browser.get("about:blank")  # a new document, so a new token in the fragment is read
    browser.get(url)
    wait_until(lambda: browser.find_element("id", "frame").get_attribute("data-shown"), "the first frame")


def shown_step(browser) -> int:
    return int(browser.find_element("id", "frame").get_attribute("data-shown"))


def page_step(browser) -> int:
    text = text_of(browser, "step-index")
    return int(text) if text.lstrip("-").isdigit() else -1


def steps_pass(browser, n: int) -> None:
    """Wait until the page has shown ``n`` more steps of the loop."""
    start = page_step(browser)
    wait_until(lambda: page_step(browser) >= start + n, f"{n} more steps on the page")


def raw_get(port: int, path: str) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=BOUND_S)
    conn.putrequest("GET", path, skip_accept_encoding=True)
    conn.endheaders()
    status = conn.getresponse().status
    conn.close()
    return status


def state(port: int) -> dict:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=BOUND_S)
    conn.request("GET", "/api/state")
    out = json.loads(conn.getresponse().read())
    conn.close()
    return out


def run_log(out: Path) -> list[dict]:
    lines = (out / "run.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines[:-1]]  # the last line may be half-written


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    proc = ViewProcess(
        ["demo", "--perception", "truth", "--steps", "1500", "--out", str(out), "--view", "127.0.0.1:0"]
    )
    proc.out = out
    yield proc
    code, stdout = proc.stop()
    assert code == 0, proc.stderr
    assert not any("Traceback" in line for line in proc.stderr)


def test_demo_page_shows_a_live_frame_and_figures(browser, demo, tmp_path):
    open_page(browser, demo.url_with_token)
    first, first_step = element_image(browser, "frame"), shown_step(browser)
    assert first.shape[:2] == (360, 640)
    assert first.std() > 10  # not blank: the rendered scene with its annotation
    figures = int(text_of(browser, "fig-steps"))
    wait_until(lambda: shown_step(browser) > first_step, "a newer frame")
    second = element_image(browser, "frame")
    assert np.abs(first.astype(int) - second.astype(int)).mean() > 0.5  # the image changes
    wait_until(lambda: int(text_of(browser, "fig-steps")) > figures, "the run's figures to update")
    assert text_of(browser, "model") == "renderer ground truth"
    assert text_of(browser, "fig-inview").endswith("%")
    assert text_of(browser, "detections").count("grasper") >= 2
    browser.find_element("id", "eye-right").click()
    wait_until(lambda: text_of(browser, "eye-title") == "RIGHT EYE", "the right eye's title")
    switched = page_step(browser)
    wait_until(lambda: shown_step(browser) > switched + 1, "a frame of the right eye")
    right = element_image(browser, "frame")
    assert np.abs(right.astype(int) - second.astype(int)).mean() > 0.5
    browser.find_element("id", "eye-right").click()
    wait_until(lambda: text_of(browser, "eye-title") == "LEFT EYE", "the left eye again")
    steps_pass(browser, 20)  # past the start-up: the latency chart has a history
    browser.save_screenshot(str(tmp_path / "view.png"))
    assert cv2.imread(str(tmp_path / "view.png")).shape[:2] == (
        browser.execute_script("return innerHeight"),
        1400,
    )
    target = os.environ.get("RAVENCAM_VIEW_SCREENSHOT")
    if target:
        browser.save_screenshot(target)


def test_demo_refuses_a_wrong_token(browser, demo):
    open_page(browser, demo.url + "#token=not-the-right-token")
    browser.find_element("id", "stop").click()
    wait_until(lambda: text_of(browser, "ctl-msg") == "refused: wrong token", "the page to show the refusal")
    wait_until(
        lambda: any(
            "refused POST /api/stop from 127.0.0.1: wrong or missing token" in line for line in demo.stderr
        ),
        "the refusal in the log",
    )
    assert state(demo.port)["controls"]["held"] is None


@pytest.mark.parametrize(
    "path",
    [
        "/../../etc/passwd",
        "/assets/../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/assets/..%2fserver.py",
        "/etc/passwd",
        "/assets/view.js/../../../hub.py",
    ],
)
def test_demo_serves_nothing_outside_the_page(demo, path):
    assert raw_get(demo.port, path) == 404


def test_demo_shadow_stops_commands_and_stop_holds(browser, demo):
    open_page(browser, demo.url_with_token)
    wait_until(lambda: any(line["sent"] for line in run_log(demo.out)), "a command of the demo (autonomy on)")
    browser.find_element("id", "autonomy-shadow").click()
    wait_until(
        lambda: "active" in browser.find_element("id", "autonomy-shadow").get_attribute("class"),
        "the page to show shadow",
    )
    switched = page_step(browser)
    steps_pass(browser, 10)
    after = [line for line in run_log(demo.out) if line["index"] > switched]
    assert len(after) >= 5 and all(line["autonomy"] == "shadow" and not line["sent"] for line in after)
    assert text_of(browser, "sent").startswith("nothing")

    browser.find_element("id", "autonomy-on").click()
    browser.find_element("id", "stop").click()
    wait_until(lambda: text_of(browser, "held") == "holding: STOP requested", "the page to show the hold")
    held = page_step(browser)
    steps_pass(browser, 10)
    after = [line for line in run_log(demo.out) if line["index"] > held]
    assert len(after) >= 5
    assert all(
        line["autonomy"] == "on" and line["refused"] == "holding: STOP requested" and not line["sent"]
        for line in after
    )
    browser.find_element("id", "resume").click()
    wait_until(lambda: text_of(browser, "held") == "", "the hold to be lifted")


def test_drive_moves_only_when_on_and_stop_holds_the_arm(browser, tmp_path):
    """``drive --camera sim`` on an arm simulator of this process: its executed list is the truth."""
    settings = Settings()
    world = SimWorld.scenario("displaced", camera=settings.camera, geometry=settings.arm.geometry)
    sim = ArmSimulator("framed", geometry=settings.arm.geometry, reboot_delay_s=0.05)
    for letter in world.start:  # where the camera was left, as the demo does
        sim.move(letter)
    with PtyServer(sim, tmp_path / "ibis") as server:
        proc = ViewProcess(
            [
                "drive",
                "--port",
                str(server.path),
                "--camera",
                "sim",
                "--scenario",
                "displaced",
                "--perception",
                "truth",
                "--steps",
                "1500",
                "--view",
                "127.0.0.1:0",
            ]
        )
        try:
            open_page(browser, proc.url_with_token)
            assert "active" in browser.find_element("id", "autonomy-shadow").get_attribute("class")
            shadow = len(sim.executed)
            steps_pass(browser, 10)
            assert len(sim.executed) == shadow  # shadow (drive's default): proposals, no moves

            browser.find_element("id", "autonomy-on").click()
            wait_until(lambda: len(sim.executed) > shadow, "the arm to move with autonomy on")
            browser.find_element("id", "autonomy-shadow").click()
            wait_until(
                lambda: "active" in browser.find_element("id", "autonomy-shadow").get_attribute("class"),
                "the page to show shadow",
            )
            steps_pass(browser, 3)  # a move sent just before the switch ends
            stopped = len(sim.executed)
            steps_pass(browser, 10)
            assert len(sim.executed) == stopped  # switching to shadow stopped the commands

            browser.find_element("id", "autonomy-on").click()
            wait_until(lambda: len(sim.executed) > stopped, "the arm to move again")
            browser.find_element("id", "stop").click()
            wait_until(
                lambda: text_of(browser, "held") == "holding: STOP requested", "the page to show the hold"
            )
            held = len(sim.executed)
            steps_pass(browser, 10)
            assert len(sim.executed) == held  # STOP: the running move ended, the arm holds
            assert text_of(browser, "sent") == "nothing: holding: STOP requested"

            sim.press_pedals(1)
            wait_until(
                lambda: text_of(browser, "pedals").startswith("PEDAL PRESSED"), "the pedal on the page"
            )
            sim.press_pedals(0)
        finally:
            code, _ = proc.stop()
    assert code == 0, proc.stderr


def _video_frame(path: Path, i: int) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_POS_FRAMES, i)
    ok, img = cap.read()
    cap.release()
    assert ok
    return img


def test_replay_shows_the_step_the_slider_selects(browser, recorded_run):
    proc = ViewProcess(["replay", str(recorded_run / "run.jsonl"), "--view", "127.0.0.1:0"])
    try:
        open_page(browser, proc.url_with_token)
        assert text_of(browser, "mode") == "replay"
        assert browser.find_element("id", "step-slider").get_attribute("max") == "11"
        browser.execute_script(
            "const s = document.getElementById('step-slider'); s.value = 7;"
            "s.dispatchEvent(new Event('input'));"
        )
        wait_until(lambda: shown_step(browser) == 7, "step 7's frame")
        assert page_step(browser) == 7
        shown = element_image(browser, "frame").astype(int)
        seven, zero = (_video_frame(recorded_run / "run.avi", i).astype(int) for i in (7, 0))
        assert np.abs(shown - seven).mean() < np.abs(shown - zero).mean()
        browser.find_element("id", "play").click()
        wait_until(lambda: shown_step(browser) == 11, "play to reach the last step")
    finally:
        code, _ = proc.stop()
    assert code == 0, proc.stderr
