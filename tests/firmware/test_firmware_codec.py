"""The firmware's frame codec (host build): CRC, parsing, and every small corruption rejected."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ibis_wire import crc16_ccitt_false, encode

CORPUS = Path(__file__).parent / "corpus" / "recorded_frames.txt"
FIRMWARE_BODY_MAX = 32
HOST_BODY_MAX = 160  # long enough for telemetry, as a host-side parser would be


def parse(host_tool: str, data: bytes, body_max: int = FIRMWARE_BODY_MAX) -> list[str]:
    result = subprocess.run([host_tool, "parse", str(body_max)], input=data, capture_output=True, check=True)
    return result.stdout.decode().splitlines()


def test_crc_check_value_and_documented_examples(host_tool):
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    examples = [b"$123456789*29B1\n", b"$C,1,I,1*F24D\n", b"$C,42,U,10*8506\n", b"$S,43*56E1\n", b"$H*283C\n"]
    assert parse(host_tool, b"".join(examples)) == [
        "FRAME 123456789",
        "FRAME C,1,I,1",
        "FRAME C,42,U,10",
        "FRAME S,43",
        "FRAME H",
    ]


@pytest.mark.parametrize(
    ("data", "why"),
    [
        (b"$C,1,I,1*F24E\n", "wrong CRC"),
        (b"$C,1,I,1*f24d\n", "lower-case hex (one flipped bit from upper case)"),
        (b"$C,1,I,1*F24\n", "three hex digits"),
        (b"$C,1,I,1*F24D0\n", "five hex digits"),
        (b"$C,1,I,1F24D\n", "no '*'"),
        (b"$C,1,I,1\n", "no CRC at all"),
        (b"$C,1,\rI,1*F24D\n", "'\\r' inside the body"),
        (b"$C,1,I,1*F24D\r\r\n", "two '\\r'"),
        (b"$C,1,I,\x811*F24D\n", "a byte outside printable ASCII"),
        (b"$" + b"H" * 33 + b"*0000\n", "a body over 32 bytes"),
    ],
)
def test_malformed_frames_are_dropped(host_tool, data, why):
    assert parse(host_tool, data) == ["DROP"], why


def test_carriage_return_before_newline_is_accepted(host_tool):
    assert parse(host_tool, b"$C,1,I,1*F24D\r\n") == ["FRAME C,1,I,1"]


def test_a_dollar_cuts_a_partial_frame_and_starts_a_new_one(host_tool):
    assert parse(host_tool, b"$C,1,I$C,1,I,1*F24D\n") == ["DROP", "FRAME C,1,I,1"]


def test_bytes_between_frames_are_ignored(host_tool):
    assert parse(host_tool, b"noise\n\x00\xff*1234\n$H*283C\nmore") == ["FRAME H"]


body_text = st.text(
    alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E, blacklist_characters="$*"),
    min_size=0,
    max_size=FIRMWARE_BODY_MAX,
)
noise = st.binary(max_size=8).map(lambda b: b.replace(b"$", b""))


@settings(max_examples=30, derandomize=True, deadline=None)
@given(st.lists(st.tuples(body_text, noise), min_size=1, max_size=8))
def test_any_stream_of_frames_and_noise_gives_back_the_frames(host_tool, items):
    # Noise is followed by '\n' so it cannot run into the next frame's '$' as a partial frame.
    stream = b"".join(n + b"\n" + encode(body) for body, n in items)
    assert parse(host_tool, stream) == [f"FRAME {body}" for body, _ in items]


def corpus_frames() -> list[str]:
    return CORPUS.read_text().splitlines(keepends=True)


def flipcheck(host_tool: str, frames: list[str]) -> list[str]:
    result = subprocess.run(
        [host_tool, "flipcheck", str(HOST_BODY_MAX)], input="".join(frames), capture_output=True, text=True
    )
    lines = result.stdout.splitlines()
    assert result.returncode == 0, lines
    return lines


def first_of_each_type() -> list[str]:
    firsts: dict[str, str] = {}
    for frame in corpus_frames():
        firsts.setdefault(frame[1], frame)
    return list(firsts.values())


def test_recorded_frames_survive_no_single_double_or_burst_error(host_tool):
    """Every single and double bit flip and every burst of up to 16 bits of one recorded frame of
    each type (B T A C S H V N) is rejected; the whole corpus is the slow test below."""
    frames = first_of_each_type()
    assert sorted(f[1] for f in frames) == sorted("BTACSHVN")
    lines = flipcheck(host_tool, frames)
    assert len(lines) == len(frames)
    for line in lines:
        fields = line.split()
        assert fields[-2:] == ["accepted", "0"], line
        bits = int(fields[1])
        assert int(fields[5]) == bits * (bits - 1) // 2


@pytest.mark.slow
def test_every_recorded_frame_survives_no_small_error(host_tool):
    frames = corpus_frames()
    lines = flipcheck(host_tool, frames)
    assert len(lines) == len(frames)
    for line in lines:
        assert line.endswith("accepted 0"), line
