"""The simulator reads host frames as the firmware does: ``ibis.protocol.HostFrameParser`` against the
firmware's own ``FrameParser`` (host build) on random streams, and ``parse_host_body`` on every kind."""

from __future__ import annotations

import shutil
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.simavr import build_host_tool

from ravencam.ibis import protocol as P


@pytest.fixture(scope="module")
def host_tool() -> str:
    if not shutil.which("g++") or not shutil.which("make"):
        pytest.skip("needs g++ and make (Debian packages g++, make)")
    return str(build_host_tool())


def firmware_events(tool: str, data: bytes) -> list[str]:
    result = subprocess.run(
        [tool, "parse", str(P.HOST_BODY_MAX)], input=data, capture_output=True, check=True
    )
    return result.stdout.decode().splitlines()


def python_events(data: bytes) -> list[str]:
    return ["DROP" if b is None else f"FRAME {b.decode()}" for b in P.HostFrameParser().bodies(data)]


good = st.sampled_from(["C,1,I,1", "S,43", "H", "V", "N,40517", "C,65535,R,100", "x" * 33]).map(P.frame)
pieces = st.one_of(
    good,
    good.map(lambda f: f[: len(f) // 2]),  # cut short
    good.map(lambda f: f.replace(b"*", b"*\r", 1)[:-1] + b"\r\n"),  # \r before \n, and a misplaced one
    st.binary(max_size=12),  # noise, '$' and '\n' included
    st.sampled_from([b"$", b"\n", b"*", b"\r\n", b"$C,1,I,1*f24d\n", b"$C,1,I,1*F24\n"]),
)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(st.lists(pieces, max_size=12))
def test_the_simulators_frame_layer_matches_the_firmwares_byte_for_byte(host_tool, parts):
    data = b"".join(parts)
    assert python_events(data) == firmware_events(host_tool, data)


@pytest.mark.parametrize(
    "body, frame",
    [
        ("C,1,I,1", P.HostFrame("C", 1, "I", 1)),
        ("C,7,X,1", P.HostFrame("C", 7, reject="REJ_MOVE")),
        ("C,7,I,0", P.HostFrame("C", 7, "I", reject="REJ_STEPS")),
        ("C,7,I,101", P.HostFrame("C", 7, "I", reject="REJ_STEPS")),
        ("C,7,I", P.HostFrame("C", 7, reject="REJ_FORMAT")),
        ("S,9", P.HostFrame("S", 9)),
        ("S,9,1", P.HostFrame("S", 9, reject="REJ_FORMAT")),
        ("C,x,I,1", P.HostFrame("C")),
        ("C,70000,I,1", P.HostFrame("C")),
        ("N,40517", P.HostFrame("N", 40517)),
        ("N,0", P.HostFrame("?")),
        ("N,65536", P.HostFrame("?")),
        ("N", P.HostFrame("?")),
        ("H", P.HostFrame("H")),
        ("HH", P.HostFrame("?")),
        ("Q", P.HostFrame("?")),
    ],
)
def test_host_frame_bodies_as_the_firmware_reads_them(body, frame):
    assert P.parse_host_body(body) == frame
