"""The IBIS driver: the one module of ravencam that imports ``serial``.

:class:`ArmDriver` opens the arm by path or pyserial URL, keeps the latest :class:`ArmState` (with its
age and the firmware-clock offset) from a reader thread, and sends moves. It refuses to move the camera
whenever it cannot be sure what the move will do:

- no command until the state is known (boot banner or first telemetry after opening) and while it is
  older than ``stale_after_s``; at most ``max_command_rate_hz`` commands a second;
- framed: every move waits for its acknowledgement, resent with the same sequence number (the firmware
  never executes a number twice) at most ``retries`` times; no move that the limits would clamp;
  a heartbeat every ``heartbeat_s`` while a move runs; on close a running move is stopped (the arm holds);
- legacy: the original firmware reports no joints, so the driver dead-reckons them from the boot pose
  with the kinematics and stops (refuses moves) when telemetry disagrees with the estimate;
- unplug: a read or write failure takes the link down at once, commands are refused, the port is
  reopened with exponential backoff, and a fresh state is required before any move.

Every message can go to a :class:`~ravencam.ibis.telemetry_log.TelemetryLog`. All times come from an
injected :class:`~ravencam.ibis.clock.Clock`. The pyserial URL ``ibissim://NAME`` reaches a simulator
registered with :func:`ravencam.ibis.sim.serve_url`.
"""

from __future__ import annotations

import errno
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from ravencam.config.arm import ArmSettings
from ravencam.errors import (
    ArmConnectionError,
    ArmError,
    ArmProtocolError,
    ArmStateError,
    ArmTimeoutError,
)
from ravencam.geometry.pose import CameraPose
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis.clock import Clock, MonotonicClock
from ravencam.ibis.telemetry_log import TelemetryLog, record_of

__all__ = ["ArmDriver", "ArmState", "LinkCounters", "SimSerial", "open_port", "MOVE_NAMES"]

log = logging.getLogger("ravencam.ibis")

MOVE_NAMES = {
    "I": "zoom in", "O": "zoom out", "U": "tilt up", "D": "tilt down", "L": "pan left", "R": "pan right",
}  # fmt: skip
_READ_TIMEOUT_S = 0.02  # real seconds a read waits for bytes: the reader's tick
_LEGACY_MAX_PENDING = 8  # unconfirmed legacy moves (the Uno's 64-byte buffer holds far more)
_LEGACY_CONFIRM_BLOCKS = 4  # blocks without progress on pending legacy moves before a loss is declared
_OFFSET_WINDOW = 256  # clock-offset samples kept (about 5 s of framed telemetry)


# --- the in-process simulator as a pyserial port ---------------------------------------------------------
class SimSerial(SerialBase):
    """A pyserial port on an in-process simulator: ``serial_for_url("ibissim://NAME")``."""

    def open(self) -> None:
        from ravencam.ibis.sim import lookup_url

        if self.is_open:
            raise SerialException("port is already open")
        try:
            self._arm = lookup_url(self.portstr)
        except ArmConnectionError as err:
            raise SerialException(str(err)) from err
        self._rx = bytearray()
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self) -> None:
        pass

    def _pull(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        try:
            self._rx += self._arm.read_available()
        except ArmConnectionError as err:
            raise SerialException(f"read failed: {err}") from err

    @property
    def in_waiting(self) -> int:
        self._pull()
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            self._pull()
            if len(self._rx) >= size or (deadline is not None and time.monotonic() >= deadline):
                out, self._rx = bytes(self._rx[:size]), self._rx[size:]
                return out
            time.sleep(0.001)  # real I/O polling of the in-process link, not a wait for clock time

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        try:
            self._arm.write(bytes(data))
        except ArmConnectionError as err:
            raise SerialException(f"write failed: {err}") from err
        return len(data)

    def reset_input_buffer(self) -> None:
        self._rx = bytearray()

    def reset_output_buffer(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    cts = dsr = cd = True
    ri = False


# pyserial looks URL handlers up as `<package>.protocol_<scheme>`.
if "ravencam.ibis.urlhandler" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("ravencam.ibis.urlhandler")


def open_port(port: str, baud: int) -> SerialBase:
    """Open ``port`` (a device path or a pyserial URL) in raw mode.

    Raises:
        ArmConnectionError: the port does not exist, access is denied, or it cannot be opened.
    """
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=_READ_TIMEOUT_S, write_timeout=1.0)
    except SerialException as err:
        code = getattr(err, "errno", None)
        if code == errno.ENOENT:
            raise ArmConnectionError(
                f"serial port {port!r} does not exist: is the arm plugged in? "
                "(list ports with: python -m serial.tools.list_ports)"
            ) from err
        if code in (errno.EACCES, errno.EPERM):
            raise ArmConnectionError(
                f"permission denied opening serial port {port!r}: add your user to the 'dialout' group "
                "(sudo usermod -aG dialout $USER) and log in again"
            ) from err
        raise ArmConnectionError(f"cannot open serial port {port!r}: {err}") from err
    except ValueError as err:  # an unknown URL scheme
        raise ArmConnectionError(f"cannot open serial port {port!r}: {err}") from err


# --- state and counters ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmState:
    """The arm as last reported.

    ``t_s``: host clock when it arrived; ``firmware_ms``: the firmware's clock; ``joints``: reported
    (framed) or dead-reckoned (legacy; ``None`` until the boot banner was seen); ``pose``: the camera's
    pose in the arm frame, mm; ``limits``/``pedals``: protocol bits (legacy: from the estimate / 0);
    ``steps_left``: steps of the running move (framed) or sent moves not yet seen in telemetry (legacy);
    ``message``: the telemetry it came from.
    """

    t_s: float
    firmware_ms: int
    pose: CameraPose
    joints: kin.Joints | None
    limits: int
    pedals: int
    steps_left: int
    message: Any = field(repr=False, compare=False)


@dataclass
class LinkCounters:
    """Link health: bytes, messages, errors, retries, reconnects and command round trips."""

    bytes_in: int = 0
    bytes_out: int = 0
    messages: int = 0
    parse_errors: int = 0
    crc_errors: int = 0
    seq_gaps: int = 0
    frames_missed: int = 0
    commands: int = 0
    retries: int = 0
    ack_timeouts: int = 0
    refused: int = 0
    link_downs: int = 0
    reconnects: int = 0
    legacy_mismatches: int = 0
    round_trips_s: deque = field(default_factory=lambda: deque(maxlen=2000), repr=False)

    def snapshot(self, parser_stats: dict[str, int] | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {k: v for k, v in self.__dict__.items() if k != "round_trips_s"}
        for key, value in (parser_stats or {}).items():
            if key != "bytes":  # the parser's byte count is bytes_in
                out[key] = out.get(key, 0) + value
        rtt = np.asarray(self.round_trips_s, dtype=np.float64)
        out["round_trip_p50_ms"] = float(np.percentile(rtt, 50) * 1000) if rtt.size else None
        out["round_trip_p99_ms"] = float(np.percentile(rtt, 99) * 1000) if rtt.size else None
        return out


# --- the driver ------------------------------------------------------------------------------------------
class ArmDriver:
    """Talks to one IBIS arm. Use as a context manager, or :meth:`open` / :meth:`close`.

    Args:
        port: device path (``/dev/ttyACM0``) or pyserial URL (``ibissim://NAME``, ``rfc2217://…``).
        settings: protocol, baud and safety limits.
        clock: where time comes from (tests inject a manual clock).
        log: telemetry log receiving every message, command and link event.
        dry_run: read the arm but never write to it; commands are logged as what would be sent.
        on_warning: called with each safety warning (also logged on ``ravencam.ibis``).
    """

    def __init__(
        self,
        port: str,
        settings: ArmSettings | None = None,
        *,
        clock: Clock | None = None,
        log: TelemetryLog | None = None,
        dry_run: bool = False,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.port = port
        self.settings = settings or ArmSettings()
        self.protocol = self.settings.protocol
        self.clock = clock or MonotonicClock()
        self.telemetry_log = log
        self.dry_run = dry_run
        self.on_warning = on_warning
        self.counters = LinkCounters()
        self.boot: P.Boot | None = None
        self._cond = threading.Condition()
        self._write_lock = threading.Lock()
        self._serial: SerialBase | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = True
        self._parser_totals: dict[str, int] = {}
        self._new_parser()
        self._state: ArmState | None = None
        self._history: deque[ArmState] = deque(maxlen=512)
        self._offsets: deque[float] = deque(maxlen=_OFFSET_WINDOW)
        self._last_firmware_ms: int | None = None
        self._last_tx_s = -np.inf
        self._last_command_s = -np.inf
        self._link_up = False
        self._link_down_s: float | None = None
        self._down_reason = ""
        self._next_reconnect_s = 0.0
        self._backoff_s = self.settings.reconnect_min_s
        self._seq = 0
        self._acks: dict[int, P.Ack] = {}
        self._awaited: set[int] = set()
        self._move_running = False
        self._bytes_seen = 0
        self._messages_seen = 0
        self._other_protocol_hint = False
        self._sniff = b""
        self._version_asked = False
        # legacy dead reckoning
        self._estimates: deque[kin.Joints] = deque()
        self._homed = False
        self._mismatch_run = 0
        self._stalled_blocks = 0
        self._inconsistent: str | None = None

    # --- life cycle ------------------------------------------------------------------------------------
    def __enter__(self) -> "ArmDriver":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self, wait: bool = True) -> "ArmDriver":
        """Open the port, start the reader and (``wait``) wait for the boot banner or first telemetry.

        Raises:
            ArmConnectionError: the port cannot be opened.
            ArmTimeoutError: nothing came from the arm within ``open_timeout_s``.
            ArmProtocolError: bytes came, but no message of the configured protocol.
        """
        self._serial = open_port(self.port, self.settings.baud_rate)
        self._closed = False
        self._stop.clear()
        with self._cond:
            self._link_up = True
        self._thread = threading.Thread(target=self._run, name=f"ibis-reader {self.port}", daemon=True)
        self._thread.start()
        if wait:
            try:
                self._wait_first_message(self.settings.open_timeout_s)
            except ArmError:
                self.close()
                raise
        return self

    def close(self) -> None:
        """Stop a running move (the arm holds), stop the reader and close the port. Idempotent."""
        if self._closed:
            return
        with self._cond:
            running = self._move_running or bool(self._state and self._state.steps_left)
        if running and self.protocol == "framed" and self._link_up:
            try:
                self._write(P.encode_stop(self._next_seq()), "stop")
            except ArmError:
                pass  # the link is gone; the firmware's heartbeat hold stops the move
        self._closed = True
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._close_serial()
        with self._cond:
            self._link_up = False
            self._cond.notify_all()

    def _close_serial(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            try:
                ser.close()
            except (SerialException, OSError):
                pass

    def _wait_first_message(self, timeout_s: float) -> None:
        with self._cond:
            ok = self.clock.wait_for(self._cond, lambda: self._messages_seen > 0, timeout_s)
            seen = self._bytes_seen
        if ok:
            return
        proto = self.protocol
        if not seen:
            raise ArmTimeoutError(
                f"no data from {self.port!r} within {timeout_s:g} s: the arm is silent "
                "(is it powered, on this port, and running its firmware?)"
            )
        hint = ""
        if self._other_protocol_hint:
            other = "legacy" if proto == "framed" else "framed"
            hint = f"; it looks like the {other} protocol: try --protocol {other}"
        raise ArmProtocolError(
            f"{self.port!r} sent {seen} bytes but no {proto} IBIS message within {timeout_s:g} s: "
            f"not an IBIS, or the wrong protocol or baud rate ({proto}: {self.settings.baud_rate} baud){hint}"
        )

    # --- reading ---------------------------------------------------------------------------------------
    def _new_parser(self) -> None:
        old = getattr(self, "_parser", None)
        if old is not None:
            for key, value in old.stats.as_dict().items():
                self._parser_totals[key] = self._parser_totals.get(key, 0) + value
        self._parser = P.FramedParser() if self.protocol == "framed" else P.LegacyParser()

    def _run(self) -> None:
        while not self._stop.is_set():
            ser = self._serial
            if ser is None:
                self._maybe_reconnect()
                self._stop.wait(0.005)  # real pacing of reconnect attempts; their timing is on the clock
                continue
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (SerialException, OSError, ArmError) as err:
                if not self._stop.is_set():
                    self._link_down(f"read failed: {err}")
                continue
            now = self.clock.now()
            if data:
                self._receive(data, now)
            self._heartbeat(now)

    def _receive(self, data: bytes, now: float) -> None:
        with self._cond:
            self.counters.bytes_in += len(data)
            self._bytes_seen += len(data)
            if not self._other_protocol_hint:
                # Reads may split a marker: look at a window over the chunk boundary.
                window = self._sniff + data
                self._sniff = window[-16:]
                self._other_protocol_hint = (
                    (b"IBIS init" in window or b"Time: " in window)
                    if self.protocol == "framed"
                    else (b"$T," in window or b"$B," in window)
                )
        for message in self._parser.feed(data):
            with self._cond:
                self._messages_seen += 1
                self._cond.notify_all()
            self._log(now, message)
            if isinstance(message, (P.Telemetry, P.LegacyTelemetry)):
                self._on_telemetry(message, now)
                if isinstance(message, P.Telemetry) and self.boot is None and not self._version_asked:
                    # The boot frame went by before the port opened (no DTR reset): ask for it. Only
                    # now, after a checked frame: "$V*DBC3" holds a 'D', tilt down on the original.
                    self._version_asked = True
                    if not self.dry_run:
                        try:
                            self._write(P.encode_version(), None)
                        except ArmError:
                            pass
            elif isinstance(message, P.Ack):
                with self._cond:
                    if message.seq in self._awaited:  # a late duplicate of a retried ack is dropped
                        self._acks[message.seq] = message
                        self._cond.notify_all()
            elif isinstance(message, (P.Boot, P.LegacyBanner)):
                self._on_boot(message, now)

    def _on_boot(self, message, now: float) -> None:
        with self._cond:
            if isinstance(message, P.Boot):
                self.boot = message
            else:
                # The original restarts from its start pose: dead reckoning starts over from there.
                self._estimates = deque([kin.start_joints(kin.ORIGINAL, self.settings.geometry)])
                self._homed = True
                self._mismatch_run = 0
                self._stalled_blocks = 0
                self._inconsistent = None
            self._offsets.clear()
            self._last_firmware_ms = None
            self._cond.notify_all()

    def _on_telemetry(self, m, now: float) -> None:
        geometry = self.settings.geometry
        with self._cond:
            if self._last_firmware_ms is not None and m.time_ms < self._last_firmware_ms:
                self._offsets.clear()  # the firmware clock restarted: a reboot
            self._last_firmware_ms = m.time_ms
            self._offsets.append(now - m.time_ms / 1000.0)
            if isinstance(m, P.Telemetry):
                joints = kin.Joints(
                    m.base_rad, m.bottom_rad, m.top_rad, m.actuator_pos,
                    float(kin.actuator_z_in(m.actuator_pos, geometry)),
                )  # fmt: skip
                pose = kin.pose_of_telemetry(m.base_rad, m.camera_mm, m.sight, geometry)
                state = ArmState(now, m.time_ms, pose, joints, m.limits, m.pedals, m.steps_left, m)
                if m.steps_left == 0:
                    self._move_running = False
            else:
                joints = self._dead_reckon(m)
                pose = kin.camera_pose(m.base_rad, m.camera_in, m.sight, geometry)
                limits = kin.limits_now(joints, geometry) if joints else 0
                state = ArmState(now, m.time_ms, pose, joints, limits, 0, len(self._estimates) - 1, m)
            self._state = state
            self._history.append(state)
            self._cond.notify_all()

    def _dead_reckon(self, m: P.LegacyTelemetry) -> kin.Joints | None:
        """Match telemetry to the estimate before or after each unconfirmed move (lock held)."""
        if not self._homed:
            return None
        tol = self.settings.legacy_tolerance_in
        geometry = self.settings.geometry
        for i, joints in enumerate(self._estimates):
            planar = kin.forward(joints.z_in, joints.top_rad, joints.bottom_rad, geometry)
            error = max(
                abs(joints.base_rad - m.base_rad),
                float(np.max(np.abs(planar.camera_in - np.asarray(m.camera_in)))),
                float(np.max(np.abs(planar.sight - np.asarray(m.sight)))),
            )
            if error <= tol:
                for _ in range(i):
                    self._estimates.popleft()
                self._mismatch_run = 0
                # The original takes one queued byte per loop: moves pending but none confirmed for
                # several blocks means a byte was lost or garbled into a non-command.
                self._stalled_blocks = 0 if i or len(self._estimates) == 1 else self._stalled_blocks + 1
                if self._stalled_blocks >= _LEGACY_CONFIRM_BLOCKS and self._inconsistent is None:
                    self._inconsistent = (
                        f"legacy dead reckoning: {len(self._estimates) - 1} sent moves not carried out after "
                        f"{self._stalled_blocks} telemetry blocks; the arm lost a command. Moves are stopped: "
                        "reset the arm (reopen the port) to re-home"
                    )
                    self.counters.legacy_mismatches += 1
                    self._warn(self._inconsistent)
                return joints
        # A lone garbled block (the legacy line has no checksum) is tolerated; two in a row are not.
        self._mismatch_run += 1
        if self._mismatch_run >= 2 and self._inconsistent is None:
            expected = kin.forward(
                self._estimates[0].z_in, self._estimates[0].top_rad, self._estimates[0].bottom_rad, geometry
            ).camera_in
            self._inconsistent = (
                f"legacy dead reckoning disagrees with telemetry: expected the camera at "
                f"({expected[0]:.2f}, {expected[1]:.2f}) in, the arm reports ({m.camera_in[0]:.2f}, "
                f"{m.camera_in[1]:.2f}) in (tolerance {tol} in); the arm moved on its own (pedals?) or "
                "lost a command. Moves are stopped: reset the arm (reopen the port) to re-home"
            )
            self.counters.legacy_mismatches += 1
            self._warn(self._inconsistent)
        return self._estimates[0]

    def _heartbeat(self, now: float) -> None:
        if self.protocol != "framed" or self.dry_run:
            return
        with self._cond:
            running = self._move_running or bool(self._state and self._state.steps_left)
        if running and now - self._last_tx_s >= self.settings.heartbeat_s:
            try:
                self._write(P.encode_heartbeat(), None)
            except ArmError:
                pass  # the reader sees the link go down

    # --- the link --------------------------------------------------------------------------------------
    def _link_down(self, reason: str) -> None:
        now = self.clock.now()
        with self._cond:
            if not self._link_up:
                return
            self._link_up = False
            self._link_down_s = now
            self._down_reason = reason
            self._state = None  # whatever comes after a reconnect must be fresh
            self._homed = False
            self._estimates.clear()
            self._move_running = False
            self.counters.link_downs += 1
            self._backoff_s = self.settings.reconnect_min_s
            self._next_reconnect_s = now + self._backoff_s
            self._cond.notify_all()
        self._close_serial()
        self._log(now, {"kind": "link", "up": False, "reason": reason})
        self._warn(f"link to {self.port!r} down: {reason}")

    def _maybe_reconnect(self) -> None:
        now = self.clock.now()
        if self._closed or now < self._next_reconnect_s:
            return
        try:
            ser = open_port(self.port, self.settings.baud_rate)
        except ArmConnectionError:
            self._backoff_s = min(self._backoff_s * 2, self.settings.reconnect_max_s)
            self._next_reconnect_s = now + self._backoff_s
            return
        self._new_parser()
        with self._cond:
            self._serial = ser
            self._link_up = True
            self.counters.reconnects += 1
            self._acks.clear()
            self._cond.notify_all()
        self._log(now, {"kind": "link", "up": True, "reconnects": self.counters.reconnects})

    @property
    def link_up(self) -> bool:
        return self._link_up

    @property
    def link_down_since_s(self) -> float | None:
        """Clock time the link went down, ``None`` while it is up."""
        return None if self._link_up else self._link_down_s

    # --- state -----------------------------------------------------------------------------------------
    @property
    def state(self) -> ArmState | None:
        """The latest arm state, ``None`` while unknown (before the first message, after a link loss)."""
        return self._state

    def state_age_s(self) -> float | None:
        state = self._state
        return None if state is None else self.clock.now() - state.t_s

    def wait_for_state(self, newer_than_s: float | None = None, timeout_s: float = 1.0) -> ArmState:
        """The first state that arrived after clock time ``newer_than_s`` (default: any state).

        Raises:
            ArmTimeoutError: none arrived within ``timeout_s`` on the driver's clock.
        """
        after = -np.inf if newer_than_s is None else newer_than_s
        with self._cond:
            ok = self.clock.wait_for(
                self._cond, lambda: self._state is not None and self._state.t_s > after, timeout_s
            )
            if not ok:
                raise ArmTimeoutError(f"no arm state from {self.port!r} within {timeout_s:g} s")
            return self._state

    def host_time_of(self, firmware_ms: int) -> float | None:
        """Host clock time of a firmware time (ms), from the smallest recent host − firmware offset."""
        with self._cond:
            if not self._offsets:
                return None
            return firmware_ms / 1000.0 + min(self._offsets)

    def state_at(self, t_s: float) -> ArmState | None:
        """The latest state reported at or before host time ``t_s`` (firmware time mapped to the host),
        to pair arm poses with camera frames; ``None`` when the history does not reach back so far."""
        with self._cond:
            if not self._offsets:
                return None
            offset = min(self._offsets)
            best = None
            for state in self._history:
                if state.firmware_ms / 1000.0 + offset <= t_s:
                    best = state
            return best

    def link_counters(self) -> dict[str, Any]:
        """All counters, the parser's included, and round-trip p50/p99 in ms."""
        totals = dict(self._parser_totals)
        for key, value in self._parser.stats.as_dict().items():
            totals[key] = totals.get(key, 0) + value
        return self.counters.snapshot(totals)

    # --- commands --------------------------------------------------------------------------------------
    def send(self, proposal) -> list[P.Ack | None]:
        """Carry out a control proposal: each of its letters (``proposal.commands``, e.g. ``"IR"``) as
        one step, the letters of one proposal counting once against the rate limit. Returns one result
        per letter (framed: its ack; legacy or dry run: ``None``)."""
        return [self._jog(letter, 1, rate_limited=i == 0) for i, letter in enumerate(proposal.commands)]

    def jog(self, move: str, steps: int = 1) -> P.Ack | None:
        """Move ``steps`` steps in direction ``move`` (``I O U D L R``).

        Framed: one move frame, waited for until acknowledged (the ack is returned); legacy: the letter
        ``steps`` times (``None``; the dead reckoning follows it, see :meth:`wait_idle`).

        Raises:
            ArmStateError: the move is refused (state unknown, stale or inconsistent; rate limit; a
                limit would clamp it; link down; rejected by the firmware).
            ArmTimeoutError: no acknowledgement after all retries.
            ArmProtocolError: ``move`` or ``steps`` is invalid.
        """
        return self._jog(move, steps, rate_limited=True)

    def wait_idle(self, timeout_s: float = 2.0) -> ArmState:
        """Wait until the arm reports no move left: framed, telemetry ``steps_left == 0``; legacy,
        telemetry has confirmed every byte sent. Returns that state.

        Raises:
            ArmTimeoutError: not idle within ``timeout_s`` on the driver's clock.
        """
        def idle() -> bool:
            state = self._state
            if state is None or state.t_s <= self._last_command_s:
                return False  # only telemetry that came after the last command can say so
            return len(self._estimates) <= 1 if self.protocol == "legacy" else state.steps_left == 0

        with self._cond:
            ok = self.clock.wait_for(self._cond, idle, timeout_s)
            if not ok:
                raise ArmTimeoutError(f"the arm on {self.port!r} did not finish its moves within {timeout_s:g} s")
            return self._state

    def _jog(self, move: str, steps: int, rate_limited: bool) -> P.Ack | None:
        if len(move) != 1 or move not in P.MOVES:
            raise ArmProtocolError(f"unknown arm command {move!r}; expected one of {' '.join(P.MOVES)}")
        if not 1 <= steps <= P.MAX_STEPS:
            raise ArmProtocolError(f"steps = {steps} is outside 1…{P.MAX_STEPS}")
        with self._cond:
            try:
                self._check_can_move(move, steps, rate_limited)
            except ArmStateError:
                self.counters.refused += 1
                raise
            self._last_command_s = self.clock.now()
            self.counters.commands += 1
        if self.protocol == "legacy":
            return self._jog_legacy(move, steps)
        return self._jog_framed(move, steps)

    def stop(self) -> P.Ack | None:
        """Framed: drop the pending steps of the running move (the arm holds where it is)."""
        if self.protocol != "framed":
            return None
        seq = self._next_seq()
        return self._exchange(P.encode_stop(seq), seq, self.settings.ack_timeout_s, "stop")

    def _check_can_move(self, move: str, steps: int, rate_limited: bool) -> None:
        """Raise ArmStateError unless a move is safe now (lock held)."""
        name = f"{MOVE_NAMES[move]} ×{steps}"
        if not self._link_up:
            raise ArmStateError(f"{name} refused: the link to {self.port!r} is down ({self._down_reason})")
        state = self._state
        if state is None or (self.protocol == "legacy" and not self._homed):
            why = (
                "no boot banner seen, so the joints are unknown (reset the arm by reopening the port)"
                if self.protocol == "legacy" and state is not None
                else "no telemetry yet"
            )
            raise ArmStateError(f"{name} refused: the arm's state is unknown ({why})")
        age = self.clock.now() - state.t_s
        if age > self.settings.stale_after_s:
            raise ArmStateError(
                f"{name} refused: the arm's state is {age:.2f} s old (limit {self.settings.stale_after_s} s)"
            )
        if self._inconsistent:
            raise ArmStateError(f"{name} refused: {self._inconsistent}")
        gap = self.clock.now() - self._last_command_s
        min_gap = 1.0 / self.settings.max_command_rate_hz
        if rate_limited and gap < min_gap:
            raise ArmStateError(
                f"{name} refused: {gap * 1000:.0f} ms since the last command, below the rate limit's "
                f"{min_gap * 1000:.0f} ms ({self.settings.max_command_rate_hz:g} commands/s)"
            )
        if state.pedals:
            raise ArmStateError(f"{name} refused: a foot pedal is pressed (pedals win)")
        if self.protocol == "legacy" and len(self._estimates) > _LEGACY_MAX_PENDING:
            raise ArmStateError(f"{name} refused: {len(self._estimates) - 1} earlier moves not yet confirmed")
        joints = self._estimates[-1] if self.protocol == "legacy" else state.joints
        variant = kin.ORIGINAL if self.protocol == "legacy" else kin.RAVENCAM
        clamps = 0
        for _ in range(steps):
            joints, bits = kin.step(joints, move, variant, self.settings.geometry)
            clamps |= bits
        if clamps:
            raise ArmStateError(
                f"{name} refused: it would clamp at {', '.join(P.limit_names(clamps))} "
                f"(limits: servos {self.settings.geometry.servo_min_rad}…"
                f"{self.settings.geometry.servo_max_rad} rad, actuator "
                f"{self.settings.geometry.actuator_pos_min}…{self.settings.geometry.actuator_pos_max})"
            )

    def _jog_legacy(self, move: str, steps: int) -> None:
        if self.dry_run:
            self._write(P.encode_legacy(move) * steps, f"{move}×{steps}")
            return None
        with self._cond:
            for _ in range(steps):
                joints, _ = kin.step(self._estimates[-1], move, kin.ORIGINAL, self.settings.geometry)
                self._estimates.append(joints)
        self._write(P.encode_legacy(move) * steps, f"{move}×{steps}")
        return None

    def _jog_framed(self, move: str, steps: int) -> P.Ack | None:
        seq = self._next_seq()
        # The ack comes when the move ends: (steps − 1) further steps 20 ms apart.
        timeout_s = self.settings.ack_timeout_s + (steps - 1) * 0.02
        with self._cond:
            self._move_running = True
        try:
            ack = self._exchange(P.encode_move(seq, move, steps), seq, timeout_s, f"{move}×{steps}")
        finally:
            with self._cond:
                self._move_running = False
        if ack is not None and ack.rejected:
            raise ArmStateError(f"{MOVE_NAMES[move]} ×{steps} rejected by the arm: {ack.status}")
        return ack

    def _next_seq(self) -> int:
        with self._cond:
            self._seq = (self._seq + 1) & P.MAX_SEQ
            return self._seq

    def _exchange(self, frame: bytes, seq: int, timeout_s: float, what: str) -> P.Ack | None:
        """Write ``frame`` and wait for the ack of ``seq``, resending the same frame up to ``retries``."""
        if self.dry_run:
            self._write(frame, what)
            return None
        with self._cond:
            self._awaited.add(seq)
        try:
            for attempt in range(1 + self.settings.retries):
                if attempt:
                    with self._cond:
                        self.counters.retries += 1
                t0 = time.perf_counter()
                self._write(frame, what if not attempt else f"{what} (retry {attempt})")
                with self._cond:
                    got = self.clock.wait_for(
                        self._cond, lambda: seq in self._acks or not self._link_up, timeout_s
                    )
                    if not self._link_up:
                        raise ArmStateError(f"{what} interrupted: the link to {self.port!r} went down")
                    if got:
                        # Wall time, so the figure means the same with a manual clock.
                        self.counters.round_trips_s.append(time.perf_counter() - t0)
                        return self._acks.pop(seq)
        finally:
            with self._cond:
                self._awaited.discard(seq)
                self._acks.pop(seq, None)
        with self._cond:
            self.counters.ack_timeouts += 1
        raise ArmTimeoutError(
            f"no acknowledgement of {what} (seq {seq}) from {self.port!r} after "
            f"{1 + self.settings.retries} tries of {timeout_s:g} s"
        )

    def _write(self, data: bytes, what: str | None) -> None:
        now = self.clock.now()
        if what is not None:
            self._log(now, {"kind": "command", "sent": data.decode("ascii").strip(), "what": what,
                            "dry_run": self.dry_run})  # fmt: skip
        if self.dry_run:
            log.info("dry run: would send %r (%s)", data, what)
            return
        with self._write_lock:
            ser = self._serial
            if ser is None:
                raise ArmStateError(f"cannot send to {self.port!r}: the link is down ({self._down_reason})")
            try:
                ser.write(data)
            except (SerialException, OSError) as err:
                self._link_down(f"write failed: {err}")
                raise ArmConnectionError(f"writing to {self.port!r} failed: {err}") from err
            self._last_tx_s = now
            self.counters.bytes_out += len(data)

    # --- helpers ---------------------------------------------------------------------------------------
    def _log(self, now: float, message) -> None:
        if self.telemetry_log is not None:
            self.telemetry_log.write(record_of(now, message))

    def _warn(self, text: str) -> None:
        log.warning(text)
        if self.on_warning is not None:
            self.on_warning(text)
