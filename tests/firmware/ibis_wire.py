"""A small, independent implementation of docs/protocol.md for the firmware tests.

Kept apart from ``ravencam.ibis`` on purpose: the firmware is checked against the document, not
against the host driver that is itself written from it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import serial

__all__ = ["Ack", "Link", "Telemetry", "crc16_ccitt_false", "encode", "split_frames"]


def crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def encode(body: str) -> bytes:
    raw = body.encode("ascii")
    return b"$" + raw + b"*%04X\n" % crc16_ccitt_false(raw)


def split_frames(data: bytes) -> tuple[list[str], int]:
    """Checked bodies in `data` (complete lines only) and the number of bad frames."""
    bodies, bad = [], 0
    for line in data.split(b"\n")[:-1]:
        start = line.rfind(b"$")
        if start < 0:
            continue
        frame = line[start + 1 :]
        body, star, crc = frame.rpartition(b"*")
        if not star or len(crc) != 4 or crc.upper() != crc or int(crc, 16) != crc16_ccitt_false(body):
            bad += 1
            continue
        bodies.append(body.decode("ascii"))
    return bodies, bad


@dataclass(frozen=True)
class Telemetry:
    frame: int
    ms: int
    base_rad: float
    bottom_rad: float
    top_rad: float
    actuator_pos: int
    z_mm: float
    cam_mm: tuple[float, float, float]
    sight: tuple[float, float, float]
    limits: int
    pedals: int
    seq: int | None
    left: int
    bad: int

    @classmethod
    def parse(cls, body: str) -> Telemetry:
        f = body.split(",")
        assert f[0] == "T" and len(f) == 19, body
        return cls(
            frame=int(f[1]),
            ms=int(f[2]),
            base_rad=float(f[3]),
            bottom_rad=float(f[4]),
            top_rad=float(f[5]),
            actuator_pos=int(f[6]),
            z_mm=float(f[7]),
            cam_mm=(float(f[8]), float(f[9]), float(f[10])),
            sight=(float(f[11]), float(f[12]), float(f[13])),
            limits=int(f[14], 16),
            pedals=int(f[15], 16),
            seq=None if f[16] == "-" else int(f[16]),
            left=int(f[17]),
            bad=int(f[18]),
        )


@dataclass(frozen=True)
class Ack:
    """``A,<seq>,<command>,<requested>,<status>,<steps>,<limits>``; ``command`` and ``requested`` (what the
    acknowledgement names) are compared only where a test asks for them."""

    seq: int
    status: str
    steps: int
    limits: int
    command: str = field(default="", compare=False)
    requested: int = field(default=0, compare=False)

    @classmethod
    def parse(cls, body: str) -> Ack:
        f = body.split(",")
        assert f[0] == "A" and len(f) == 7, body
        return cls(int(f[1]), f[4], int(f[5]), int(f[6], 16), f[2], int(f[3]))


class Link:
    """The test's end of the serial line: send frames, collect what comes back, by wall-clock time."""

    def __init__(self, port: serial.Serial) -> None:
        self.port = port
        self.pending = b""
        self.bodies: list[str] = []  # every checked body received, in order
        self.cursor = 0  # bodies before this index have been looked at by wait_for
        self.bad = 0
        self.raw = b""

    def send(self, body: str) -> None:
        self.write(encode(body))

    def write(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def pump(self) -> None:
        """Read what is waiting (waiting at most the port's timeout for a first byte)."""
        data = self.port.read(max(1, self.port.in_waiting))
        self.raw += data
        self.pending += data
        cut = self.pending.rfind(b"\n") + 1
        bodies, bad = split_frames(self.pending[:cut])
        self.pending = self.pending[cut:]
        self.bad += bad
        self.bodies.extend(bodies)

    def skip_received(self) -> None:
        """Mark everything received so far as seen, so the next wait_for sees only newer frames."""
        while self.port.in_waiting:
            self.pump()
        self.cursor = len(self.bodies)

    def wait_for(self, prefix: str, timeout_s: float = 5.0, heartbeat_s: float | None = None) -> str:
        """The next body (after those already looked at) starting with `prefix`; sends `H` every
        `heartbeat_s` while waiting."""
        deadline = time.monotonic() + timeout_s
        next_beat = time.monotonic()
        while True:
            while self.cursor < len(self.bodies):
                body = self.bodies[self.cursor]
                self.cursor += 1
                if body.startswith(prefix):
                    return body
            if time.monotonic() >= deadline:
                raise AssertionError(
                    f"no frame starting {prefix!r} within {timeout_s} s; got {self.bodies[-5:]}"
                )
            if heartbeat_s is not None and time.monotonic() >= next_beat:
                self.send("H")
                next_beat = time.monotonic() + heartbeat_s
            self.pump()

    def open_session(self, session: int = 1, timeout_s: float = 5.0) -> str:
        """Send ``N,<session>`` and wait for the boot frame that echoes it (``bodies`` keeps every frame)."""
        self.send(f"N,{session}")
        boot = self.wait_for("B,", timeout_s)
        while not boot.endswith(f",{session}"):
            boot = self.wait_for("B,", timeout_s)
        return boot

    def ack(self, seq: int, timeout_s: float = 5.0, heartbeat_s: float | None = 0.1) -> Ack:
        return Ack.parse(self.wait_for(f"A,{seq},", timeout_s, heartbeat_s))

    def telemetry(self, timeout_s: float = 2.0) -> Telemetry:
        """The next telemetry frame in the stream."""
        return Telemetry.parse(self.wait_for("T,", timeout_s))

    def latest_telemetry(self, timeout_s: float = 2.0) -> Telemetry:
        """The first telemetry frame sent after now."""
        self.skip_received()
        return self.telemetry(timeout_s)

    def command(self, seq: int, move: str, steps: int, timeout_s: float = 10.0) -> tuple[Ack, Telemetry]:
        """Send a move, wait for its ack (heartbeating), then the first telemetry after the ack."""
        self.send(f"C,{seq},{move},{steps}")
        ack = self.ack(seq, timeout_s)
        return ack, self.telemetry()
