"""The suite's guard (tests/conftest.py) fails a test that leaks an ibissim:// registration, a thread or
a pty, and passes one that cleans up."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"

LEAKY = """
import os, threading
import pytest
from ravencam.ibis.sim import ArmSimulator, close_url, serve_url

def test_registration():
    serve_url(ArmSimulator("framed"), "leaky")

def test_thread():
    threading.Thread(target=threading.Event().wait, name="forgotten", daemon=True).start()

def test_pty():
    global KEPT
    KEPT = os.openpty()

def test_clean():
    url = serve_url(ArmSimulator("framed"), "tidy")
    close_url(url)
    master, slave = os.openpty()
    os.close(master), os.close(slave)
    t = threading.Thread(target=lambda: None)
    t.start(); t.join()

@pytest.mark.allow_leaks("the test says so")
def test_allowed():
    serve_url(ArmSimulator("framed"), "allowed")
"""


def test_the_guard_fails_each_kind_of_leak_and_nothing_else(tmp_path):
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / "test_leaky.py").write_text(LEAKY)
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", str(tmp_path)],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
        env={**os.environ, "TESTS_LEAK_GRACE_S": "0.3"},
    )  # fmt: skip
    out = result.stdout
    assert "5 passed, 3 errors" in out, out  # a leak is an error at the leaky test's teardown
    assert "test_registration leaked ibissim:// registrations leaky (close them with close_url)" in out
    assert "test_thread leaked threads 'forgotten'" in out
    assert "test_pty leaked pty descriptors" in out and "/dev/ptmx" in out
