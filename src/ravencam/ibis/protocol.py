"""Both IBIS protocols as pure code: frame encoding and incremental parsers. No I/O.

The framed protocol is ravencam's firmware (docs/protocol.md): ASCII lines ``$<body>*<crc>\\n`` with a
CRC-16/CCITT-FALSE of the body in 4 upper-case hex digits. :class:`FramedParser` takes bytes in any
chunks and returns :class:`Boot`, :class:`Ack` and :class:`Telemetry` messages; every rejected frame is
counted in :class:`FramedStats`, never raised. :class:`HostFrameParser` and :func:`parse_host_body` read
host frames as the firmware does (the simulator's input). Version 2 (docs/protocol.md): host sessions
(``N``) and acknowledgements that name their command. The legacy protocol of the original firmware lives
in :mod:`ravencam.ibis.legacy` and is re-exported here.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ravencam.errors import ArmValueError
from ravencam.ibis.legacy import (
    LegacyBanner,
    LegacyParser,
    LegacyStats,
    LegacyTelemetry,
    encode_legacy,
)
from ravencam.ibis.timing import HOST_BODY_MAX
from ravencam.moves import MOVES

__all__ = [
    "PROTOCOL_VERSION",
    "MOVES",
    "MAX_STEPS",
    "ACK_STATUSES",
    "LIMIT_NAMES",
    "PEDAL_NAMES",
    "crc16_ccitt_false",
    "frame",
    "encode_move",
    "encode_stop",
    "encode_heartbeat",
    "encode_version",
    "encode_session",
    "HostFrame",
    "HostFrameParser",
    "parse_host_body",
    "HOST_BODY_MAX",
    "MAX_SESSION",
    "Boot",
    "Ack",
    "Telemetry",
    "FramedStats",
    "FramedParser",
    "parse_frame",
    "format_boot",
    "format_ack",
    "format_telemetry",
    "limit_names",
    "LegacyBanner",
    "LegacyTelemetry",
    "LegacyParser",
    "LegacyStats",
    "encode_legacy",
]

PROTOCOL_VERSION = 2  # 2: host sessions (N), acknowledgements that name their command (docs/protocol.md)
MAX_STEPS = 100
MAX_SEQ = 0xFFFF
MAX_SESSION = 0xFFFF
ACK_STATUSES = (
    "DONE", "CLAMP", "HOLD", "STOP", "SUPER", "PEDAL",
    "REJ_MOVE", "REJ_STEPS", "REJ_FORMAT", "REJ_PEDAL", "REJ_SESSION",
)  # fmt: skip
LIMIT_NAMES = (
    "base_min", "base_max", "bottom_min", "bottom_max", "top_min", "top_max",
    "actuator_min", "actuator_max", "unreachable",
)  # fmt: skip
PEDAL_NAMES = ("tilt_up", "tilt_down", "zoom_in", "zoom_out", "pan_left", "pan_right")
# The longest firmware frame is a 124-byte telemetry line; anything much longer lost its end.
MAX_FRAME_BYTES = 160

_CRC_TABLE = []
for _i in range(256):
    _c = _i << 8
    for _ in range(8):
        _c = ((_c << 1) ^ 0x1021) & 0xFFFF if _c & 0x8000 else (_c << 1) & 0xFFFF
    _CRC_TABLE.append(_c)
del _i, _c


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR (``123456789`` → 0x29B1)."""
    crc = 0xFFFF
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def frame(body: str) -> bytes:
    """``$<body>*<CRC>\\n`` for a body of printable ASCII without ``$`` or ``*``."""
    raw = body.encode("ascii")
    return b"$%s*%04X\n" % (raw, crc16_ccitt_false(raw))


def _check_seq(seq: int) -> None:
    if not 0 <= seq <= MAX_SEQ:
        raise ArmValueError(f"sequence number {seq} is outside 0…{MAX_SEQ}")


def check_move(move: str, steps: int = 1) -> None:
    """Raise :class:`~ravencam.errors.ArmValueError` unless ``move`` is a letter of
    :data:`ravencam.moves.MOVES` and ``steps`` is within 1…100."""
    if not isinstance(move, str) or len(move) != 1 or move not in MOVES:
        raise ArmValueError(f"unknown arm command {move!r}; expected one of {' '.join(MOVES)}")
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS:
        raise ArmValueError(f"steps = {steps!r} is outside 1…{MAX_STEPS}")


def encode_move(seq: int, move: str, steps: int = 1) -> bytes:
    """The move frame ``C,<seq>,<move>,<steps>``.

    Raises:
        ArmValueError: ``move`` is not one of ``I O U D L R``, ``steps`` outside 1…100, or ``seq``
            outside 0…65535 (a ``ValueError``: the arguments are wrong, not the wire).
    """
    _check_seq(seq)
    check_move(move, steps)
    return frame(f"C,{seq},{move},{steps}")


def encode_stop(seq: int) -> bytes:
    """The stop frame ``S,<seq>``: drop the pending steps of the running move."""
    _check_seq(seq)
    return frame(f"S,{seq}")


def encode_heartbeat() -> bytes:
    """The heartbeat frame ``H``."""
    return frame("H")


def encode_version() -> bytes:
    """The version request ``V`` (answered with a boot frame)."""
    return frame("V")


def encode_session(session: int) -> bytes:
    """The session frame ``N,<session>`` (1…65535): a new host; the firmware forgets every remembered
    acknowledgement and answers with a boot frame carrying ``session``."""
    if isinstance(session, bool) or not isinstance(session, int) or not 1 <= session <= MAX_SESSION:
        raise ArmValueError(f"session = {session!r} is outside 1…{MAX_SESSION}")
    return frame(f"N,{session}")


@dataclass(frozen=True)
class Boot:
    """Boot frame ``B``: sent after reset and in answer to ``V`` or ``N``. ``reset_flags``: the MCUSR
    bits; ``session``: the host session of the last ``N`` (``None`` before one, and always from a
    version-1 firmware, whose boot frame has no such field)."""

    protocol: int
    firmware: str
    reset_flags: int
    session: int | None = None


@dataclass(frozen=True)
class Ack:
    """Acknowledgement ``A`` of a move or stop: what it acknowledges (``move``: the letter, ``S`` for a
    stop, ``-`` when the firmware could not read it; ``steps``: the steps asked for, 0 for a stop or
    when unreadable), its status, the steps taken and the limit bits it hit."""

    seq: int
    status: str
    steps_done: int
    limits: int
    move: str = "-"
    steps: int = 0

    @property
    def rejected(self) -> bool:
        return self.status.startswith("REJ_")


@dataclass(frozen=True)
class Telemetry:
    """Telemetry ``T`` (50 Hz): joints, the camera point (mm) and sight in the arm frame, flags, counters.

    ``last_seq`` is ``None`` before the first accepted move.
    """

    frame: int
    time_ms: int
    base_rad: float
    bottom_rad: float
    top_rad: float
    actuator_pos: int
    z_mm: float
    camera_mm: tuple[float, float, float]
    sight: tuple[float, float, float]
    limits: int
    pedals: int
    last_seq: int | None
    steps_left: int
    bad_frames: int


def limit_names(bits: int) -> list[str]:
    """Names of the set limit bits, e.g. ``0x008`` → ``["bottom_max"]``."""
    return [name for i, name in enumerate(LIMIT_NAMES) if bits >> i & 1]


# Field grammars, strict: the firmware prints exactly these widths, and a garbled frame that slipped
# past the CRC must still fit them.
_UINT = r"(0|[1-9]\d{0,9})"
_DEC4 = r"(-?\d{1,2}\.\d{4})"
_DEC1 = r"(-?\d{1,5}\.\d)"
# The session field is new in version 2; a version-1 boot frame (without it) is still read, so that the
# driver can say which firmware it found.
_BOOT = re.compile(r"B,([1-9]\d{0,4}),([\x21-\x2b\x2d-\x7e]{1,40}),([0-9A-F]{2})(?:,(-|[1-9]\d{0,4}))?\Z")
_ACK = re.compile(rf"A,{_UINT},([{MOVES}S-]),{_UINT},({'|'.join(ACK_STATUSES)}),{_UINT},([0-9A-F]{{3}})\Z")
_TELEMETRY = re.compile(
    rf"T,{_UINT},{_UINT},{_DEC4},{_DEC4},{_DEC4},{_UINT},{_DEC1},{_DEC1},{_DEC1},{_DEC1},"
    rf"{_DEC4},{_DEC4},{_DEC4},([0-9A-F]{{3}}),([0-9A-F]{{2}}),({_UINT[1:-1]}|-),{_UINT},{_UINT}\Z"
)
_FRAME = re.compile(rb"\$([\x20-\x29\x2b-\x7e]{1,%d})\*([0-9A-F]{4})\Z" % MAX_FRAME_BYTES)


def _u16(text: str) -> int | None:
    value = int(text)
    return value if value <= MAX_SEQ else None


def parse_frame(line: bytes) -> Boot | Ack | Telemetry | str:
    """Decode one line (without its ``\\n``; a trailing ``\\r`` is allowed) into a message.

    Returns the message, or the name of the check that rejected it: ``"format"`` (not a frame),
    ``"crc"`` (checksum mismatch), ``"body"`` (a good CRC around an unknown or malformed body).
    """
    if line.endswith(b"\r"):
        line = line[:-1]
    found = _FRAME.match(line)
    if found is None:
        return "format"
    body = found[1]
    if crc16_ccitt_false(body) != int(found[2], 16):
        return "crc"
    text = body.decode("ascii")
    kind = text[0]
    if kind == "T" and (m := _TELEMETRY.match(text)):
        g = m.groups()
        frame_no, seq = _u16(g[0]), None if g[15] == "-" else _u16(g[15])
        sight = (float(g[10]), float(g[11]), float(g[12]))
        if frame_no is None or (g[15] != "-" and seq is None) or abs(math.hypot(*sight) - 1.0) > 1e-3:
            return "body"
        return Telemetry(
            frame=frame_no,
            time_ms=int(g[1]),
            base_rad=float(g[2]),
            bottom_rad=float(g[3]),
            top_rad=float(g[4]),
            actuator_pos=int(g[5]),
            z_mm=float(g[6]),
            camera_mm=(float(g[7]), float(g[8]), float(g[9])),
            sight=sight,
            limits=int(g[13], 16),
            pedals=int(g[14], 16),
            last_seq=seq,
            steps_left=int(g[16]),
            bad_frames=int(g[17]),
        )
    if kind == "A" and (m := _ACK.match(text)):
        seq, steps, done = _u16(m[1]), int(m[3]), int(m[5])
        if seq is None or steps > MAX_STEPS or done > MAX_STEPS:
            return "body"
        return Ack(seq, m[4], done, int(m[6], 16), m[2], steps)
    if kind == "B" and (m := _BOOT.match(text)):
        session = None if m[4] in (None, "-") else _u16(m[4])
        if m[4] not in (None, "-") and session is None:
            return "body"
        return Boot(int(m[1]), m[2], int(m[3], 16), session)
    return "body"


@dataclass
class FramedStats:
    """What the framed parser saw. ``parse_errors`` counts every rejected frame (of any kind)."""

    bytes: int = 0
    messages: int = 0
    parse_errors: int = 0
    crc_errors: int = 0
    format_errors: int = 0
    body_errors: int = 0
    overlong_frames: int = 0
    cut_frames: int = 0
    seq_gaps: int = 0
    frames_missed: int = 0
    noise_bytes: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class FramedParser:
    """Incremental parser of the firmware's frames: ``feed(bytes) -> messages``; never raises.

    A ``$`` always starts a new frame (dropping a partial one, counted ``cut_frames``); bytes outside a
    frame are ignored (``noise_bytes``); a frame longer than 160 bytes is dropped. Gaps in the telemetry
    ``frame`` counter are counted (``seq_gaps`` events, ``frames_missed`` frames); a boot frame restarts
    the count.
    """

    def __init__(self) -> None:
        self.stats = FramedStats()
        self._buffer = bytearray()
        self._in_frame = False
        self._overlong = False
        self._last_frame: int | None = None

    def feed(self, data: bytes) -> list[Boot | Ack | Telemetry]:
        out: list[Boot | Ack | Telemetry] = []
        self.stats.bytes += len(data)
        i, n = 0, len(data)
        while i < n:
            if not self._in_frame:
                start = data.find(b"$", i)
                if start < 0:
                    self.stats.noise_bytes += n - i
                    return out
                self.stats.noise_bytes += start - i
                self._in_frame, self._overlong = True, False
                self._buffer = bytearray(b"$")
                i = start + 1
                continue
            # Inside a frame: up to the next '$' or '\n', whichever comes first.
            nl = data.find(b"\n", i)
            dollar = data.find(b"$", i)
            stop = min(x for x in (nl, dollar, n) if x >= 0)
            if not self._overlong:
                self._buffer += data[i:stop]
                if len(self._buffer) > MAX_FRAME_BYTES + 7:
                    self._overlong = True
                    self._buffer.clear()
            i = stop
            if stop == n:
                return out
            if data[stop] == 0x24:  # '$' before the end of the line: the partial frame is lost
                self.stats.cut_frames += 1
                self.stats.parse_errors += 1
                self._in_frame = False
                continue
            i = stop + 1
            self._in_frame = False
            if self._overlong:
                self.stats.overlong_frames += 1
                self.stats.parse_errors += 1
                continue
            self._decode(bytes(self._buffer), out)
        return out

    def _decode(self, line: bytes, out: list) -> None:
        message = parse_frame(line)
        if isinstance(message, str):
            self.stats.parse_errors += 1
            setattr(self.stats, f"{message}_errors", getattr(self.stats, f"{message}_errors") + 1)
            return
        self.stats.messages += 1
        if isinstance(message, Boot):
            self._last_frame = None
        elif isinstance(message, Telemetry):
            if self._last_frame is not None:
                missed = (message.frame - self._last_frame - 1) % (MAX_SEQ + 1)
                # A counter that went backwards by a little is a reboot whose boot frame was lost.
                if 0 < missed < 0x8000:
                    self.stats.seq_gaps += 1
                    self.stats.frames_missed += missed
            self._last_frame = message.frame
        out.append(message)


def _fmt(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}"
    return text[1:] if text == "-" + "0." + "0" * decimals else text  # the firmware prints no "-0.0"


def format_boot(message: Boot) -> bytes:
    session = "-" if message.session is None else str(message.session)
    return frame(f"B,{message.protocol},{message.firmware},{message.reset_flags:02X},{session}")


def format_ack(message: Ack) -> bytes:
    m = message
    return frame(f"A,{m.seq},{m.move},{m.steps},{m.status},{m.steps_done},{m.limits:03X}")


def format_telemetry(m: Telemetry) -> bytes:
    """The telemetry frame of ``m`` as the firmware prints it (4 decimals angles, 1 decimal mm)."""
    fields = [
        "T",
        str(m.frame),
        str(m.time_ms),
        _fmt(m.base_rad, 4),
        _fmt(m.bottom_rad, 4),
        _fmt(m.top_rad, 4),
        str(m.actuator_pos),
        _fmt(m.z_mm, 1),
        *(_fmt(c, 1) for c in m.camera_mm),
        *(_fmt(s, 4) for s in m.sight),
        f"{m.limits:03X}",
        f"{m.pedals:02X}",
        "-" if m.last_seq is None else str(m.last_seq),
        str(m.steps_left),
        str(m.bad_frames),
    ]
    return frame(",".join(fields))


# --- host frames, as the firmware reads them (firmware/arduino/ibis/frame.cpp) -----------------------------
@dataclass(frozen=True)
class HostFrame:
    """A checked host frame's fields, as the firmware's ``parse_host_frame`` gives them.

    ``kind``: ``C`` move, ``S`` stop, ``H`` heartbeat, ``V`` version, ``N`` session, ``?`` unknown (dropped);
    ``seq``: the sequence number (C/S) or the session (N), ``None`` when unreadable (a C/S frame so is
    dropped); ``move``: the letter, ``""`` when not one; ``steps``: 0 when not 1…100; ``reject``: ``""``,
    ``REJ_MOVE``, ``REJ_STEPS`` or ``REJ_FORMAT``.
    """

    kind: str
    seq: int | None = None
    move: str = ""
    steps: int = 0
    reject: str = ""


_DECIMAL5 = re.compile(r"\d{1,5}\Z")


def parse_host_body(body: str) -> HostFrame:
    """The fields of a host frame body whose CRC matched (docs/protocol.md, "Host → firmware")."""
    if not body:
        return HostFrame("?")
    kind, fields = body[0], body.split(",")
    if kind in "HV":
        return HostFrame(kind if body == kind else "?")
    if kind == "N":
        ok = len(fields) == 2 and body[1:2] == "," and _DECIMAL5.match(fields[1])
        value = int(fields[1]) if ok else 0
        return HostFrame("N", value) if 1 <= value <= MAX_SESSION else HostFrame("?")
    if kind not in "CS" or body[1:2] != "," or len(fields) < 2 or not _DECIMAL5.match(fields[1]):
        return HostFrame(kind if kind in "CS" else "?")
    seq = int(fields[1])
    if seq > MAX_SEQ:
        return HostFrame(kind)
    if kind == "S":
        return HostFrame("S", seq, reject="" if len(fields) == 2 else "REJ_FORMAT")
    if len(fields) != 4:
        return HostFrame("C", seq, reject="REJ_FORMAT")
    move, steps = fields[2], fields[3]
    if len(move) != 1 or move not in MOVES:
        return HostFrame("C", seq, reject="REJ_MOVE")
    if not re.fullmatch(r"\d{1,3}", steps) or not 1 <= int(steps) <= MAX_STEPS:
        return HostFrame("C", seq, move, reject="REJ_STEPS")
    return HostFrame("C", seq, move, int(steps))


class HostFrameParser:
    """The firmware's byte-at-a-time frame parser (``FrameParser`` in frame.cpp), for the simulator.

    ``feed(bytes) -> [HostFrame]``; ``dropped`` counts every frame it dropped (bad CRC, malformed,
    overlong, cut by a new ``$``, unknown type, a C/S frame without a readable sequence number), as the
    firmware's telemetry field ``bad``.
    """

    def __init__(self, body_max: int = HOST_BODY_MAX) -> None:
        self.body_max = body_max
        self.dropped = 0
        self._state = "idle"  # idle, body, crc, cr, skip
        self._body = bytearray()
        self._crc = b""

    def feed(self, data: bytes) -> list[HostFrame]:
        out: list[HostFrame] = []
        for body in self.bodies(data):
            message = HostFrame("?") if body is None else parse_host_body(body.decode("ascii"))
            if message.kind == "?" or (message.kind in "CS" and message.seq is None):
                self.dropped += 1
            else:
                out.append(message)
        return out

    def bodies(self, data: bytes) -> list[bytes | None]:
        """The frame layer alone: each checked body, or ``None`` for a dropped frame, in order (the
        events of the firmware's ``FrameParser::push``: ``kFrame``, ``kDropped``)."""
        out: list[bytes | None] = []
        for byte in data:
            event = self._push(byte)
            if event is not _NONE:
                out.append(event)
        return out

    def _push(self, byte: int):
        state = self._state
        if byte == 0x24:  # '$' always starts a new frame; a partial one is dropped
            self._state, self._body, self._crc = "body", bytearray(), b""
            return None if state in ("body", "crc", "cr") else _NONE
        if state == "idle":
            return _NONE
        if state == "skip":
            if byte == 0x0A:
                self._state = "idle"
            return _NONE
        if state == "body":
            if byte == 0x2A:  # '*'
                self._state = "crc"
                return _NONE
            if byte == 0x0A:
                self._state = "idle"
                return None
            if not 0x20 <= byte <= 0x7E or len(self._body) >= self.body_max:
                self._state = "skip"
                return None
            self._body.append(byte)
            return _NONE
        if state == "crc" and len(self._crc) < 4:
            if byte in b"0123456789ABCDEF":
                self._crc += bytes([byte])
                return _NONE
            self._state = "idle" if byte == 0x0A else "skip"
            return None
        if state == "crc" and byte == 0x0D:
            self._state = "cr"
            return _NONE
        if byte != 0x0A:
            self._state = "skip"
            return None
        self._state = "idle"
        return bytes(self._body) if crc16_ccitt_false(bytes(self._body)) == int(self._crc, 16) else None


_NONE = object()  # no event for this byte
