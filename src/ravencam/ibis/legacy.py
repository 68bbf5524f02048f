"""The original IBIS firmware's protocol: single-byte commands in, blocks of text lines out. Pure, no I/O.

Facts of the original firmware (9600 baud, ``\\r\\n`` line ends, values with two decimals)::

    IBIS initialized                 ← once after boot (the Uno resets when the port opens)
    kinUpdate                        ← noise lines may appear anywhere
    Time: 1234
    Base Servo Pos: 1.57 radians
    xCam: 2.84 inches
    yCam: 2.53 inches
    xCamVec: 0.99 inches
    yCamVec: -0.11 inches
    xIn / bottomServoMove / …        ← echoes of moves
    <blank line>                     ← end of the block

There is no integrity check, so :class:`LegacyParser` accepts a block only when all six fields arrived
since its ``Time:`` line and the values are physically plausible; everything else is counted in
:class:`LegacyStats`, never raised.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from ravencam.errors import ArmValueError
from ravencam.moves import MOVES

__all__ = [
    "BANNER",
    "NOISE_LINES",
    "LegacyBanner",
    "LegacyTelemetry",
    "LegacyStats",
    "LegacyParser",
    "encode_legacy",
    "format_legacy_block",
    "arduino_float",
]

BANNER = "IBIS initialized"
# Lines the original prints besides the block; counted as noise, not as errors.
NOISE_LINES = frozenset(
    {
        "kinUpdate",
        "bottomServoMove",
        "topServoMove",
        "baseServoMove",
        "xIn",
        "xOut",
        "yUp",
        "yDown",
        "zLeft",
        "zRight",
    }
)
MAX_LINE_BYTES = 128  # the longest real line is 30 bytes; more means a lost line end or garbage

_NUM = r"-?\d+(?:\.\d+)?"
# Anchored at the end and searched (not matched): garbage glued before a line's key is skipped.
_LINE = re.compile(
    rf"(?:(?P<banner>{BANNER})"
    rf"|Time: (?P<time>\d+)"
    rf"|Base Servo Pos: (?P<base>{_NUM}) radians"
    rf"|(?P<key>xCamVec|yCamVec|xCam|yCam): (?P<inches>{_NUM}) inches"
    rf"|(?P<noise>{'|'.join(sorted(NOISE_LINES))}))\Z"
)
_FIELDS = ("base", "xCam", "yCam", "xCamVec", "yCamVec")


@dataclass(frozen=True)
class LegacyBanner:
    """The boot line: the arm (re)started from its start pose."""

    text: str = BANNER


@dataclass(frozen=True)
class LegacyTelemetry:
    """One block: firmware time, base angle, and the planar camera point and sight vector.

    ``camera_in`` is ``(r, y)`` in inches; ``sight`` the unit sight vector ``(r, y)`` (the firmware
    labels it inches).
    """

    time_ms: int
    base_rad: float
    camera_in: tuple[float, float]
    sight: tuple[float, float]


@dataclass
class LegacyStats:
    """What the parser saw: ``parse_errors`` counts every rejected line or block."""

    bytes: int = 0
    lines: int = 0
    messages: int = 0
    noise_lines: int = 0
    parse_errors: int = 0
    incomplete_blocks: int = 0
    implausible_blocks: int = 0
    overlong_lines: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class _Block:
    time_ms: int
    values: dict[str, float] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return all(k in self.values for k in _FIELDS)


class LegacyParser:
    """Incremental parser of the original firmware's output: ``feed(bytes) -> messages``.

    Any chunking of a stream yields the same messages. A block is emitted at its blank line, or at the
    next ``Time:`` line or banner when its blank line was lost; a block cut short (by a reboot, a lost
    line) is dropped and counted. Never raises on input.
    """

    def __init__(self) -> None:
        self.stats = LegacyStats()
        self._buffer = bytearray()
        self._skipping = False  # inside an overlong line: drop until its end
        self._block: _Block | None = None

    def feed(self, data: bytes) -> list[LegacyBanner | LegacyTelemetry]:
        out: list[LegacyBanner | LegacyTelemetry] = []
        self.stats.bytes += len(data)
        start = 0
        while True:
            end = data.find(b"\n", start)
            if end < 0:
                self._buffer += data[start:]
                if len(self._buffer) > MAX_LINE_BYTES:
                    if not self._skipping:
                        self.stats.overlong_lines += 1
                        self.stats.parse_errors += 1
                    self._skipping = True
                    self._buffer.clear()
                return out
            self._buffer += data[start:end]
            start = end + 1
            line = bytes(self._buffer)
            self._buffer.clear()
            if self._skipping:
                self._skipping = False
                continue
            if len(line) > MAX_LINE_BYTES:
                self.stats.overlong_lines += 1
                self.stats.parse_errors += 1
                continue
            self._line(line.rstrip(b"\r"), out)

    def _line(self, raw: bytes, out: list) -> None:
        self.stats.lines += 1
        if not raw:
            self._finish(out, at_blank=True)
            return
        found = _LINE.search(raw.decode("latin-1"))
        if found is None:
            self.stats.parse_errors += 1
            return
        if found["noise"]:
            self.stats.noise_lines += 1
        elif found["banner"]:
            self._finish(out, at_blank=False)
            self.stats.messages += 1
            out.append(LegacyBanner())
        elif found["time"] is not None:
            self._finish(out, at_blank=False)
            self._block = _Block(int(found["time"]))
        elif self._block is None:
            self.stats.parse_errors += 1  # a field before any Time: line (port opened mid-block)
        else:
            key = "base" if found["base"] is not None else found["key"]
            if key in self._block.values:
                self.stats.parse_errors += 1  # a lost Time: line between two blocks
                self._block = None
                return
            self._block.values[key] = float(found["base"] if key == "base" else found["inches"])

    def _finish(self, out: list, at_blank: bool) -> None:
        block, self._block = self._block, None
        if block is None:
            return
        if not block.complete:
            self.stats.incomplete_blocks += 1
            self.stats.parse_errors += 1
            return
        v = block.values
        message = LegacyTelemetry(
            block.time_ms, v["base"], (v["xCam"], v["yCam"]), (v["xCamVec"], v["yCamVec"])
        )
        if not _plausible(message):
            self.stats.implausible_blocks += 1
            self.stats.parse_errors += 1
            return
        self.stats.messages += 1
        out.append(message)


# Servo angles are limited to 0.17…2.97 rad; printed with two decimals, a unit vector's norm stays
# within 0.01·√2 of one. Anything else is a garbled digit that the protocol cannot detect otherwise.
def _plausible(m: LegacyTelemetry) -> bool:
    norm = math.hypot(*m.sight)
    reach = math.hypot(*m.camera_in)
    return 0.16 <= m.base_rad <= 2.98 and abs(norm - 1.0) <= 0.015 and reach <= 40.0


def encode_legacy(command: str) -> bytes:
    """The single byte of a command letter (``I O U D L R``).

    Raises:
        ArmValueError: ``command`` is not one of the six letters.
    """
    if not isinstance(command, str) or len(command) != 1 or command not in MOVES:
        raise ArmValueError(f"unknown arm command {command!r}; expected one of {' '.join(MOVES)}")
    return command.encode("ascii")


def arduino_float(value: float, digits: int = 2) -> str:
    """``Serial.print(double)`` of the Arduino core: add half the last digit, then truncate."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf"
    if abs(value) > 4294967040.0:
        return "ovf"
    sign = "-" if value < 0 else ""
    scaled = math.trunc((abs(value) + 0.5 / 10**digits) * 10**digits)
    whole, frac = divmod(scaled, 10**digits)
    return f"{sign}{whole}.{frac:0{digits}d}" if digits else f"{sign}{whole}"


def format_legacy_block(
    message: LegacyTelemetry, before: tuple[str, ...] = ("kinUpdate",), after: tuple[str, ...] = ()
) -> bytes:
    """The bytes the original firmware prints for one loop: noise, the six fields, echoes, a blank line."""
    lines = [
        *before,
        f"Time: {message.time_ms}",
        f"Base Servo Pos: {arduino_float(message.base_rad)} radians",
        f"xCam: {arduino_float(message.camera_in[0])} inches",
        f"yCam: {arduino_float(message.camera_in[1])} inches",
        f"xCamVec: {arduino_float(message.sight[0])} inches",
        f"yCamVec: {arduino_float(message.sight[1])} inches",
        *after,
        "",
    ]
    return "".join(line + "\r\n" for line in lines).encode("ascii")
