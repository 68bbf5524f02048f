"""Suite-wide guards: a test that leaves something running fails (issue 15, habits); ravencam's cache
lies in the session's temporary folder.

After each test, whatever it started must be gone within a few seconds of real time (threads end,
descriptors close): an ``ibissim://`` registration (:func:`ravencam.ibis.sim.serve_url` without
:func:`~ravencam.ibis.sim.close_url`), a thread, or a pseudo-terminal descriptor. Fixtures of a wider
scope (module, session) set up before the test and are not counted. A test that must leave something
behind says so with ``@pytest.mark.allow_leaks("why")``.
"""

from __future__ import annotations

import os
import sys
import threading
import time

import pytest

# Real seconds for threads to end and descriptors to close after a test's own teardown.
_GRACE_S = float(os.environ.get("TESTS_LEAK_GRACE_S", "5"))


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers", "allow_leaks(reason): the test may leave threads, ptys or ibissim URLs"
    )


def _pty_fds() -> set[tuple[int, str]]:
    found = set()
    try:
        names = os.listdir("/proc/self/fd")
    except OSError:
        return found
    for name in names:
        try:
            target = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue
        if target == "/dev/ptmx" or target.startswith("/dev/pts/"):
            found.add((int(name), target))
    return found


def _registrations() -> set[str]:
    sim = sys.modules.get("ravencam.ibis.sim")
    return set(getattr(sim, "_REGISTRY", {})) if sim is not None else set()


def _leaks(threads_before, ptys_before, registrations_before) -> list[str]:
    threads = [t for t in threading.enumerate() if t not in threads_before and t.is_alive()]
    ptys = sorted(_pty_fds() - ptys_before)
    registrations = sorted(_registrations() - registrations_before)
    problems = []
    if registrations:
        problems.append(
            "ibissim:// registrations " + ", ".join(registrations) + " (close them with close_url)"
        )
    if threads:
        problems.append("threads " + ", ".join(repr(t.name) for t in threads))
    if ptys:
        problems.append("pty descriptors " + ", ".join(f"{fd} → {target}" for fd, target in ptys))
    return problems


@pytest.fixture(autouse=True)
def _no_leaks(request):
    if request.node.get_closest_marker("allow_leaks"):
        yield
        return
    threads_before = set(threading.enumerate())
    ptys_before = _pty_fds()
    registrations_before = _registrations()
    yield
    deadline = time.monotonic() + _GRACE_S
    while (
        problems := _leaks(threads_before, ptys_before, registrations_before)
    ) and time.monotonic() < deadline:
        time.sleep(0.01)  # real I/O threads ending, not a wait for clock time
    if problems:
        pytest.fail(f"{request.node.nodeid} leaked " + "; ".join(problems), pytrace=False)


@pytest.fixture(scope="session", autouse=True)
def _eager_backbone():
    """The suite's real-time loops run the eager backbone (``perception.compile = off`` where settings
    come from the environment): torch.compile costs some 10 s a process, paid back over a run but not
    over a test's few frames. tests/perception/test_compile.py compiles."""
    before = os.environ.get("RAVENCAM_PERCEPTION__COMPILE")
    os.environ["RAVENCAM_PERCEPTION__COMPILE"] = "off"
    yield
    if before is None:
        os.environ.pop("RAVENCAM_PERCEPTION__COMPILE", None)
    else:
        os.environ["RAVENCAM_PERCEPTION__COMPILE"] = before


@pytest.fixture(scope="session", autouse=True)
def _own_cache(tmp_path_factory):
    """ravencam's cache (int8 ranges of models calibrated on first use) and torch.compile's (the
    backbone's compiled code) in the session's temporary folder, for this process and the subprocesses it
    starts: never in the user's home or a /tmp that outlives the session, so every run starts cold."""
    names = ("XDG_CACHE_HOME", "TORCHINDUCTOR_CACHE_DIR")
    before = {name: os.environ.get(name) for name in names}
    for name in names:
        os.environ[name] = str(tmp_path_factory.mktemp(name.lower()))
    yield
    for name, value in before.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
