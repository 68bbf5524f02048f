"""Headless Chromium (Debian's ``chromium`` and ``chromium-driver``) and ``ravencam … --view`` processes."""

from __future__ import annotations

import queue
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from support.processes import popen_interruptible

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
# This machine's network is closed: nothing in the browser may try to reach out.
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--window-size=1400,1000",
    "--force-device-scale-factor=1",
)
BOUND_S = 60.0  # a bound for a failing test; every wait returns as soon as its condition holds


def missing_browser() -> str | None:
    missing = [p.name for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing:
        return f"needs {', '.join(missing)}: the Debian packages chromium and chromium-driver (.ci/apt-packages.txt)"
    return None


def quit_chromium(driver) -> None:
    driver.quit()
    driver._ravencam_profile.cleanup()


def start_chromium():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    profile = tempfile.TemporaryDirectory(prefix="ravencam-chromium-")
    opts.add_argument(f"--user-data-dir={profile.name}")  # a fresh profile per session
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    driver._ravencam_profile = profile  # removed with the driver
    return driver


def wait_until(cond: Callable[[], object], what: str, bound_s: float = BOUND_S):
    """Poll ``cond`` until it is truthy (its value is returned); fail naming ``what`` after ``bound_s``."""
    deadline = time.monotonic() + bound_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def element_image(driver, element_id: str) -> np.ndarray:
    """A screenshot of one element, BGR."""
    png = driver.find_element("id", element_id).screenshot_as_png
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


def text_of(driver, element_id: str) -> str:
    return driver.find_element("id", element_id).text


class ViewProcess:
    """``python -m ravencam ARGS`` with ``--view``: its URL (with the token) and its stderr lines."""

    URL = re.compile(r"^view: (http://\S+)$")

    def __init__(self, args: list[str]) -> None:
        self.args = args
        self.proc = popen_interruptible(
            [sys.executable, "-m", "ravencam", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.stderr: list[str] = []
        self._lines: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.url_with_token = self._wait_url()
        self.url = self.url_with_token.split("#", 1)[0]
        self.token = self.url_with_token.split("#token=", 1)[1]
        self.port = int(self.url.rsplit(":", 1)[1].strip("/"))

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.stderr.append(line.rstrip("\n"))
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)

    def _wait_url(self) -> str:
        while True:
            line = self._lines.get(timeout=BOUND_S)
            if line is None:
                raise AssertionError(f"ravencam {' '.join(self.args)} ended before serving: {self.stderr}")
            m = self.URL.match(line)
            if m:
                return m.group(1)

    def stop(self) -> tuple[int, str]:
        """Ctrl-C (the run ends, the arm holds); the exit status and stdout."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=BOUND_S)
        self._reader.join(timeout=BOUND_S)
        out = self.proc.stdout.read()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return self.proc.returncode, out
