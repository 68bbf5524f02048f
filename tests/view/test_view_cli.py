"""The ``--view`` options' error paths, as a user meets them: one sentence on stderr, exit status 2."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest


def ravencam(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ravencam", *args], capture_output=True, text=True, timeout=timeout_s
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["demo", "--view", "70000"], "error: --view '70000': port 70000 is outside 0…65535"),
        (
            ["demo", "--view", "host:http"],
            "error: --view 'host:http': the port 'http' is not a number (expected [HOST:]PORT)",
        ),
        (["demo", "--view-token", "abcdefghij"], "error: --view-token needs --view [HOST:]PORT"),
        (
            ["replay", "run.jsonl", "--view-token", "abcdefghij"],
            "error: --view-token needs --view [HOST:]PORT",
        ),
        (
            [
                "demo",
                "--perception",
                "truth",
                "--steps",
                "10",
                "--view",
                "127.0.0.1:0",
                "--view-token",
                "abc",
            ],
            "error: --view-token: a token needs at least 8 characters, got 3",
        ),
    ],
)
def test_bad_view_options_are_one_sentence(args, message, tmp_path):
    done = ravencam(*args, "--out", str(tmp_path)) if args[0] == "demo" else ravencam(*args)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines()[-1] == message
    assert "Traceback" not in done.stderr


def test_a_busy_port_is_one_sentence(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = ravencam(
            "demo",
            "--perception",
            "truth",
            "--steps",
            "10",
            "--out",
            str(tmp_path),
            "--view",
            f"127.0.0.1:{port}",
        )
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert (
        last.startswith(f"error: --view 127.0.0.1:{port}: cannot serve there (")
        and "Traceback" not in done.stderr
    )


def test_replay_view_of_a_missing_log(tmp_path):
    done = ravencam("replay", str(tmp_path / "run.jsonl"), "--view", "127.0.0.1:0")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == f"error: {tmp_path / 'run.jsonl'}: run log not found"


def test_help_names_the_view():
    for command in ("drive", "demo", "replay"):
        out = ravencam(command, "--help").stdout
        assert "--view" in out and "--view-token" in out
