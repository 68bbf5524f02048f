"""The pure protocol code: encoders, both incremental parsers, chunking, garbage, fuzz and bit flips."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.errors import ArmProtocolError, ArmValueError
from ravencam.ibis import protocol as P
from ravencam.ibis.legacy import (
    LegacyBanner,
    LegacyParser,
    LegacyTelemetry,
    arduino_float,
    encode_legacy,
    format_legacy_block,
)

# --- streams ---------------------------------------------------------------------------------------------
TELEMETRY = P.Telemetry(
    frame=7, time_ms=123456, base_rad=1.57, bottom_rad=2.97, top_rad=0.17, actuator_pos=40, z_mm=-7.0,
    camera_mm=(65.1, 65.1, 0.1), sight=(0.9943, -0.1064, 0.0008), limits=0x058, pedals=0, last_seq=None,
    steps_left=0, bad_frames=0,
)  # fmt: skip


def framed_messages(n: int, seed: int = 0) -> list:
    rng = random.Random(seed)
    out: list = [P.Boot(2, "ravencam-ibis/0.2.0", 0x02, rng.choice([None, 1, 65535]))]
    for i in range(n):
        if rng.random() < 0.2:
            out.append(P.Ack(rng.randrange(65536), rng.choice(P.ACK_STATUSES), rng.randrange(101),
                             rng.randrange(0x200), rng.choice("IOUDLRS-"), rng.randrange(101)))  # fmt: skip
        else:
            out.append(
                P.Telemetry(
                    frame=i & 0xFFFF,
                    time_ms=20 * i,
                    base_rad=round(rng.uniform(0.17, 2.97), 4),
                    bottom_rad=round(rng.uniform(0.17, 2.97), 4),
                    top_rad=round(rng.uniform(0.17, 2.97), 4),
                    actuator_pos=rng.randrange(40, 146),
                    z_mm=round(rng.uniform(-7, 140), 1),
                    camera_mm=tuple(round(rng.uniform(-500, 500), 1) for _ in range(3)),
                    sight=(0.6, -0.8, 0.0),
                    limits=rng.randrange(0x100),
                    pedals=rng.randrange(64),
                    last_seq=rng.choice([None, rng.randrange(65536)]),
                    steps_left=rng.randrange(100),
                    bad_frames=rng.randrange(65536),
                )  # fmt: skip
            )
    return out


def encode(message) -> bytes:
    if isinstance(message, P.Telemetry):
        return P.format_telemetry(message)
    if isinstance(message, P.Ack):
        return P.format_ack(message)
    return P.format_boot(message)


def legacy_messages(n: int, seed: int = 0) -> list[LegacyTelemetry]:
    rng = random.Random(seed)
    out = []
    for i in range(n):
        tilt = rng.uniform(-1.2, 1.2)
        out.append(
            LegacyTelemetry(
                time_ms=140 * i,
                base_rad=round(rng.uniform(0.17, 2.97), 2),
                camera_in=(round(rng.uniform(0, 20), 2), round(rng.uniform(-5, 15), 2)),
                sight=(float(arduino_float(math.cos(tilt))), float(arduino_float(math.sin(tilt)))),
            )  # fmt: skip
        )
    return out


def legacy_stream(messages, seed: int = 0) -> bytes:
    rng = random.Random(seed)
    echoes = [(), ("xIn", "bottomServoMove", "topServoMove"), ("zLeft", "baseServoMove")]
    return b"IBIS initialized\r\n" + b"".join(
        format_legacy_block(m, before=("kinUpdate",), after=rng.choice(echoes)) for m in messages
    )


def feed_chunks(parser, data: bytes, cuts: list[int]) -> list:
    out, last = [], 0
    for cut in sorted(set(c % (len(data) + 1) for c in cuts)) + [len(data)]:
        out += parser.feed(data[last:cut])
        last = cut
    return out


# --- framed: encoding ------------------------------------------------------------------------------------
def test_crc_check_value_and_the_documented_examples():
    assert P.crc16_ccitt_false(b"123456789") == 0x29B1
    assert P.encode_move(1, "I", 1) == b"$C,1,I,1*F24D\n"
    assert P.encode_move(42, "U", 10) == b"$C,42,U,10*8506\n"
    assert P.encode_stop(43) == b"$S,43*56E1\n"
    assert P.encode_heartbeat() == b"$H*283C\n"
    assert P.encode_version() == b"$V*DBC3\n"
    assert P.parse_frame(b"$A,42,U,10,CLAMP,10,008*EB25") == P.Ack(42, "CLAMP", 10, 0x008, "U", 10)
    assert P.parse_frame(b"$A,7,-,0,REJ_MOVE,0,000*8269") == P.Ack(7, "REJ_MOVE", 0, 0, "-", 0)
    assert P.parse_frame(b"$A,3,S,0,DONE,0,000*312A") == P.Ack(3, "DONE", 0, 0, "S", 0)
    assert P.encode_session(40517) == b"$N,40517*D705\n"
    assert P.parse_frame(b"$B,2,ravencam-ibis/0.2.0,02,40517*0DF4") == P.Boot(
        2, "ravencam-ibis/0.2.0", 2, 40517
    )
    assert P.parse_frame(b"$B,2,ravencam-ibis/0.2.0,01,-*39F1") == P.Boot(2, "ravencam-ibis/0.2.0", 1, None)
    # The version-1 acknowledgement (no command, no steps) is no longer accepted.
    assert P.parse_frame(b"$A,42,CLAMP,10,008*535A") == "body"
    example = b"$T,0,0,1.5700,2.9700,0.1700,40,-7.0,65.1,65.1,0.1,0.9943,-0.1064,0.0008,058,00,-,0,0*D80D"
    t = P.parse_frame(example)
    assert isinstance(t, P.Telemetry) and t.limits == 0x058 and t.last_seq is None
    assert P.format_telemetry(t) == example + b"\n"
    # A version-1 boot frame is still read, so that the driver can name the old firmware.
    assert P.parse_frame(b"$B,1,ravencam-ibis/0.1.0,01*ED2E") == P.Boot(1, "ravencam-ibis/0.1.0", 1)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: P.encode_move(1, "X", 1), r"unknown arm command 'X'; expected one of I O U D L R"),
        (lambda: P.encode_move(1, "I", 0), r"steps = 0 is outside 1…100"),
        (lambda: P.encode_move(1, "I", 101), r"steps = 101 is outside 1…100"),
        (lambda: P.encode_move(70000, "I", 1), r"sequence number 70000 is outside 0…65535"),
        (lambda: P.encode_stop(-1), r"sequence number -1 is outside 0…65535"),
        (lambda: encode_legacy("d"), r"unknown arm command 'd'; expected one of I O U D L R"),
        (lambda: P.encode_session(0), r"session = 0 is outside 1…65535"),
        (lambda: P.encode_session(65536), r"session = 65536 is outside 1…65535"),
    ],
)
def test_encoders_reject_bad_arguments_with_the_allowed_range(call, message):
    # A bad argument is a ValueError (ArmValueError), not a wire error (ArmProtocolError).
    with pytest.raises(ArmValueError, match=message) as raised:
        call()
    assert isinstance(raised.value, ValueError) and not isinstance(raised.value, ArmProtocolError)


def test_parse_frame_names_the_check_that_failed():
    good = P.encode_heartbeat().rstrip(b"\n")
    assert P.parse_frame(good[:-1] + b"D") == "crc"
    assert P.parse_frame(b"$H*283c") == "format"  # lower-case hex: one flipped bit 0x20 away
    assert P.parse_frame(b"H*283C") == "format"
    assert P.parse_frame(good) == "body"  # a host frame is not a firmware message
    assert P.limit_names(0x10C) == ["bottom_min", "bottom_max", "unreachable"]


# --- framed: the incremental parser ----------------------------------------------------------------------
@settings(max_examples=200, derandomize=True, deadline=None)
@given(cuts=st.lists(st.integers(0, 10**6), max_size=40), seed=st.integers(0, 1000))
def test_framed_any_chunking_gives_the_same_messages(cuts, seed):
    messages = framed_messages(12, seed)
    stream = b"".join(encode(m) for m in messages)
    parser = P.FramedParser()
    assert feed_chunks(parser, stream, cuts) == messages
    assert parser.stats.parse_errors == 0


@settings(max_examples=200, derandomize=True, deadline=None)
@given(garbage=st.lists(st.binary(max_size=40), min_size=13, max_size=13), seed=st.integers(0, 1000))
def test_framed_garbage_between_frames_never_loses_a_frame(garbage, seed):
    messages = framed_messages(12, seed)
    # Garbage may hold a '$' that starts a bogus frame; a real frame's own '$' always ends it.
    stream = b"".join(g + encode(m) for g, m in zip(garbage, messages))
    assert P.FramedParser().feed(stream) == messages


def test_framed_telemetry_gaps_are_counted_and_a_boot_restarts_the_count():
    parser = P.FramedParser()
    frames = [P.format_telemetry(TELEMETRY.__class__(**{**TELEMETRY.__dict__, "frame": f})) for f in
              (65534, 65535, 0, 3, 4)]  # fmt: skip
    parser.feed(b"".join(frames))
    assert (parser.stats.seq_gaps, parser.stats.frames_missed) == (1, 2)
    parser.feed(P.format_boot(P.Boot(1, "x/1", 1)) + frames[0])
    assert parser.stats.seq_gaps == 1


def test_framed_cut_and_overlong_frames_are_counted_not_raised():
    parser = P.FramedParser()
    good = P.format_telemetry(TELEMETRY)
    out = parser.feed(good[:30] + good + b"$" + b"A" * 500 + b"\n" + good)
    assert out == [TELEMETRY, TELEMETRY]
    assert parser.stats.cut_frames == 1 and parser.stats.overlong_frames == 1


def _fuzz_inputs(seed: int, count: int, valid: list[bytes]):
    rng = random.Random(seed)
    alphabet = b"$*,\n\r0123456789ABCDEF.-TAB:IBSnitalzedxyCamVecRs "
    for _ in range(count):
        kind = rng.random()
        if kind < 0.3:
            yield bytes(rng.randrange(256) for _ in range(rng.randrange(48)))
        elif kind < 0.6:
            yield bytes(rng.choice(alphabet) for _ in range(rng.randrange(64)))
        else:
            base = bytearray(rng.choice(valid))
            for _ in range(rng.randrange(1, 4)):
                op = rng.random()
                i = rng.randrange(len(base) + 1)
                if op < 0.4 and base:
                    base[min(i, len(base) - 1)] = rng.randrange(256)
                elif op < 0.7:
                    base[i:i] = bytes(rng.choice(alphabet) for _ in range(rng.randrange(1, 6)))
                else:
                    del base[i : i + rng.randrange(1, 8)]
            yield bytes(base)


def test_fuzz_100k_inputs_never_raise_out_of_either_parser():
    valid = [encode(m) for m in framed_messages(30, 3)]
    legacy = legacy_stream(legacy_messages(3, 4))
    valid += [legacy[i : i + 40] for i in range(0, len(legacy), 17)]
    framed, old = P.FramedParser(), LegacyParser()
    fresh_framed, fresh_old = 0, 0
    count = 0
    for data in _fuzz_inputs(2024, 100_000, valid):
        count += 1
        # A long-lived parser carries state between inputs; a fresh one sees each input alone.
        framed.feed(data)
        old.feed(data)
        if count % 10 == 0:
            fresh_framed += len(P.FramedParser().feed(data))
            fresh_old += len(LegacyParser().feed(data))
    assert count == 100_000
    assert framed.stats.bytes == old.stats.bytes > 2_000_000
    # A message accepted from fuzz must still parse back to itself (no half-decoded objects).
    for message in framed.feed(encode(TELEMETRY)):
        assert message == TELEMETRY


# --- framed: bit errors ----------------------------------------------------------------------------------
CORPUS = [
    P.format_ack(P.Ack(42, "CLAMP", 10, 0x008, "U", 10)),
    P.format_boot(P.Boot(2, "ravencam-ibis/0.2.0", 0x01, 40517)),
    P.format_telemetry(TELEMETRY),
]


def _accepted_if_flipped(frame: bytes, bits: list[int]) -> bool:
    data = bytearray(frame)
    for bit in bits:
        data[bit >> 3] ^= 0x80 >> (bit & 7)
    out = P.FramedParser().feed(bytes(data))
    return bool(out)


@pytest.mark.parametrize("frame", CORPUS, ids=["ack", "boot", "telemetry"])
def test_every_single_and_double_bit_flip_is_rejected(frame):
    body = frame.rstrip(b"\n")
    n = len(body) * 8  # every bit of the line but its '\n' (a lost '\n' is caught by the next '$')
    accepted = 0
    for i in range(n):
        data = bytearray(body)
        data[i >> 3] ^= 0x80 >> (i & 7)
        accepted += not isinstance(P.parse_frame(bytes(data)), str)
        for j in range(i + 1, n):
            d2 = bytearray(data)
            d2[j >> 3] ^= 0x80 >> (j & 7)
            accepted += not isinstance(P.parse_frame(bytes(d2)), str)
    assert accepted == 0


@pytest.mark.parametrize("frame", CORPUS, ids=["ack", "boot", "telemetry"])
def test_every_solid_burst_up_to_16_bits_and_sampled_bursts_are_rejected(frame):
    n = len(frame) * 8
    rng = random.Random(16)
    bursts = 0
    for start in range(n):
        for length in range(1, 17):
            if start + length > n:
                break
            # solid: every bit of the window flipped; sampled: first and last bit, random inside
            patterns = [(1 << length) - 1]
            if length > 2:
                patterns += [(1 << (length - 1)) | 1 | (rng.getrandbits(length - 2) << 1) for _ in range(3)]
            for pattern in patterns:
                bits = [start + k for k in range(length) if pattern >> k & 1]
                assert not _accepted_if_flipped(frame, bits), (start, length, pattern)
                bursts += 1
    assert bursts > 4 * n


@pytest.mark.parametrize("max_bits", [12, pytest.param(16, marks=pytest.mark.slow)], ids=["12-bit", "16-bit"])
def test_every_burst_of_an_ack_frame_is_rejected(max_bits):
    """Every burst (first and last bit flipped, any pattern between) of up to ``max_bits`` bits; the
    default suite goes to 12 bits (~1 s), the slow one to 16 (~20 s, 5 million frames)."""
    frame = CORPUS[0].rstrip(b"\n")
    n = len(frame) * 8
    for start in range(n):
        for length in range(1, max_bits + 1):
            if start + length > n:
                break
            for middle in range(1 << (length - 2)) if length > 1 else [0]:
                pattern = 1 if length == 1 else (1 << (length - 1)) | 1 | (middle << 1)
                data = bytearray(frame)
                for k in range(length):
                    if pattern >> k & 1:
                        data[(start + k) >> 3] ^= 0x80 >> ((start + k) & 7)
                assert isinstance(P.parse_frame(bytes(data)), str), (start, length, middle)


def test_random_corruption_of_10000_frames_lets_none_through():
    rng = random.Random(10_000)
    frames = [encode(m) for m in framed_messages(200, 9)]
    through = 0
    for _ in range(10_000):
        frame = bytearray(rng.choice(frames))
        for _ in range(rng.randrange(1, 6)):
            frame[rng.randrange(len(frame) - 1)] = rng.randrange(256)  # never the final '\n'
        for message in P.FramedParser().feed(bytes(frame)):
            through += encode(message) != bytes(frame)  # a corrupted frame that decoded
    assert through == 0


# --- legacy ----------------------------------------------------------------------------------------------
def test_legacy_block_with_noise_and_echoes():
    messages = legacy_messages(5, 1)
    parser = LegacyParser()
    out = parser.feed(legacy_stream(messages, 1))
    assert out == [LegacyBanner(), *messages]
    assert parser.stats.parse_errors == 0 and parser.stats.noise_lines >= 5


def test_legacy_accepts_bare_newlines():
    messages = legacy_messages(3, 2)
    stream = legacy_stream(messages).replace(b"\r\n", b"\n")
    assert LegacyParser().feed(stream) == [LegacyBanner(), *messages]


@settings(max_examples=200, derandomize=True, deadline=None)
@given(cuts=st.lists(st.integers(0, 10**6), max_size=60), seed=st.integers(0, 1000))
def test_legacy_any_chunking_gives_the_same_messages(cuts, seed):
    messages = legacy_messages(6, seed)
    stream = legacy_stream(messages, seed)
    assert feed_chunks(LegacyParser(), stream, cuts) == [LegacyBanner(), *messages]


@settings(max_examples=200, derandomize=True, deadline=None)
@given(garbage=st.lists(st.binary(max_size=30), min_size=6, max_size=6), seed=st.integers(0, 1000))
def test_legacy_garbage_between_blocks_never_loses_a_block(garbage, seed):
    messages = legacy_messages(6, seed)
    blocks = [format_legacy_block(m) for m in messages]
    stream = b"".join(g + b for g, b in zip(garbage, blocks))
    out = [m for m in LegacyParser().feed(stream) if isinstance(m, LegacyTelemetry)]
    assert out == messages


def test_legacy_block_cut_by_a_reboot_is_dropped_and_counted():
    first, second = legacy_messages(2, 5)
    whole = format_legacy_block(first)
    stream = whole[: len(whole) // 2] + b"IBIS initialized\r\n" + format_legacy_block(second)
    parser = LegacyParser()
    assert parser.feed(stream) == [LegacyBanner(), second]
    assert parser.stats.incomplete_blocks == 1


def test_legacy_block_with_lost_blank_line_is_kept_at_the_next_time_line():
    first, second = legacy_messages(2, 6)
    stream = format_legacy_block(first)[:-2] + format_legacy_block(second)
    assert LegacyParser().feed(stream) == [first, second]


def test_legacy_implausible_and_overlong_input_is_counted():
    bad = LegacyTelemetry(1, 1.57, (2.0, 2.0), (0.5, 0.5))  # not a unit sight vector: a garbled digit
    parser = LegacyParser()
    assert parser.feed(format_legacy_block(bad) + b"x" * 1000 + b"\r\nnan\r\n") == []
    assert parser.stats.implausible_blocks == 1 and parser.stats.overlong_lines == 1
    assert parser.stats.parse_errors == 3


def test_arduino_float_rounds_like_the_arduino_core():
    # Half up after adding 0.005 (Python's format would give "0.12" for 0.125: half to even).
    assert [arduino_float(v) for v in (0.125, -0.001, 1.005, 0.0, float("nan"))] == [
        "0.13", "-0.00", "1.00", "0.00", "nan",
    ]  # fmt: skip


FIRMWARE_CORPUS = Path(__file__).resolve().parents[1] / "firmware" / "corpus" / "recorded_frames.txt"


def test_every_frame_recorded_from_the_firmware_parses_and_formats_back():
    # the corpus holds host frames too; the host parses what the firmware sends: B, A and T
    lines = [line for line in FIRMWARE_CORPUS.read_bytes().split(b"\n") if line[:2] in (b"$B", b"$A", b"$T")]
    assert len(lines) >= 10
    parser = P.FramedParser()
    messages = parser.feed(b"\n".join(lines) + b"\n")
    assert len(messages) == len(lines) and parser.stats.parse_errors == 0
    assert [encode(m).rstrip(b"\n") for m in messages] == lines
