"""The IBIS driver: one :class:`ArmDriver` API over either protocol. With the URL handler
(``ibis/urlhandler``), the one place in ravencam that imports ``serial``.

:class:`ArmDriver` is the shared base, the way python-can's bus is: it opens the arm by path or pyserial
URL (exclusively: a second process on the same port is refused, naming the one that holds it), runs the
reader thread, takes the link down and reconnects, keeps the latest :class:`ArmState` (with its age and
the firmware-clock offset), and checks every move against the same rules before a protocol sees it:

- no command until the state is known and while it is older than ``stale_after_s``; at most
  ``max_command_rate_hz`` commands a second; none while a pedal is pressed; none that the limits would
  clamp (checked on the joints the protocol's link reports, with its firmware's kinematics);
- unplug: a read or write failure takes the link down at once, commands are refused, the port is
  reopened with exponential backoff, and a fresh state is required before any move;
- :meth:`ArmDriver.stop` may be called from any thread (a web view's STOP button): moves not yet written
  are not written, and the framed arm drops its running move at once.

What differs by protocol lives in one link class each (:mod:`ravencam.ibis.link_framed`,
:mod:`ravencam.ibis.link_legacy`): the parser, the session, acknowledgements, heartbeats and retries
(framed), dead reckoning and joint recovery (legacy).

Every message can go to a :class:`~ravencam.ibis.telemetry_log.TelemetryLog`. All times come from an
injected :class:`~ravencam.ibis.clock.Clock`. The pyserial URL ``ibissim://NAME`` reaches a simulator
registered with :func:`ravencam.ibis.sim.serve_url`.
"""

from __future__ import annotations

import errno
import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import serial
from serial.serialutil import SerialBase, SerialException

from ravencam.config.arm import ArmSettings
from ravencam.errors import (
    ArmBusyError,
    ArmConnectionError,
    ArmError,
    ArmProtocolError,
    ArmStateError,
    ArmTimeoutError,
)
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis.clock import Clock, MonotonicClock
from ravencam.ibis.ports import describe_holders, port_holders
from ravencam.ibis.state import ArmState, LinkCounters
from ravencam.ibis.telemetry_log import TelemetryLog, record_of
from ravencam.ibis.urlhandler.protocol_ibissim import SimSerial
from ravencam.moves import NAME_OF

__all__ = ["ArmDriver", "ArmState", "LinkCounters", "SimSerial", "open_port", "port_holders", "MOVE_NAMES"]

log = logging.getLogger("ravencam.ibis")

MOVE_NAMES = NAME_OF  # kept for callers of the old name: "I" → "zoom in"
_READ_TIMEOUT_S = 0.02  # real seconds a read waits for bytes: the reader's tick
_OFFSET_WINDOW = 256  # clock-offset samples kept (about 5 s of framed telemetry)


# pyserial looks URL handlers up as `<package>.protocol_<scheme>`.
if "ravencam.ibis.urlhandler" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("ravencam.ibis.urlhandler")


# --- the port --------------------------------------------------------------------------------------------
def _busy_message(port: str) -> str:
    holders = port_holders(port)
    if not holders:
        return f"serial port {port!r} is in use: another process holds its exclusive lock; close that first"
    return (
        f"serial port {port!r} is in use by another process, {describe_holders(holders)}: "
        f"stop it first (one process at a time talks to the arm)"
    )


def open_port(port: str, baud: int) -> SerialBase:
    """Open ``port`` (a device path or a pyserial URL) in raw mode, exclusively (``flock``).

    Raises:
        ArmBusyError: another process holds the port (the message names it).
        ArmConnectionError: the port does not exist, access is denied, or it cannot be opened.
    """
    try:
        return serial.serial_for_url(
            port, baudrate=baud, timeout=_READ_TIMEOUT_S, write_timeout=1.0, exclusive=True
        )
    except SerialException as err:
        code = getattr(err, "errno", None)
        if code in (errno.EAGAIN, errno.EWOULDBLOCK) or "exclusively lock" in str(err):
            raise ArmBusyError(_busy_message(port)) from err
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
        from ravencam.ibis.link_framed import FramedLink
        from ravencam.ibis.link_legacy import LegacyLink

        self.port = port
        self.settings = settings or ArmSettings()
        self.clock = clock or MonotonicClock()
        self.telemetry_log = log
        self.dry_run = dry_run
        self.on_warning = on_warning
        self.counters = LinkCounters()
        self._cond = threading.Condition()
        self._write_lock = threading.Lock()
        self._serial: SerialBase | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = True
        self._parser_totals: dict[str, int] = {}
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
        self._bytes_seen = 0
        self._messages_seen = 0
        self._other_protocol_hint = False
        self._sniff = b""
        self._stops = 0  # stop() calls so far: a move started before the latest one is not sent
        self.link = {"framed": FramedLink, "legacy": LegacyLink}[self.settings.protocol](self)
        self._parser = self.link.new_parser()

    @property
    def protocol(self) -> str:
        return self.link.name

    @property
    def boot(self) -> P.Boot | None:
        """The framed firmware's last boot frame (``None`` for the legacy protocol)."""
        return self.link.boot

    # --- life cycle ------------------------------------------------------------------------------------
    def __enter__(self) -> ArmDriver:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self, wait: bool = True) -> ArmDriver:
        """Open the port, start the reader and (``wait``) wait until the arm can take moves: the first
        telemetry, and for the framed protocol this host's session confirmed.

        Raises:
            ArmBusyError: another process holds the port.
            ArmConnectionError: the port cannot be opened.
            ArmTimeoutError: nothing came from the arm within ``open_timeout_s``.
            ArmProtocolError: bytes came, but no message of the configured protocol, or a firmware of
                another protocol version.
        """
        self._serial = open_port(self.port, self.settings.baud_rate)
        self._closed = False
        self._stop.clear()
        with self._cond:
            self._link_up = True
            self.link.on_open()
        self._thread = threading.Thread(target=self._run, name=f"ibis-reader {self.port}", daemon=True)
        self._thread.start()
        if wait:
            try:
                self._wait_ready(self.settings.open_timeout_s)
            except ArmError:
                self.close()
                raise
        return self

    def close(self) -> None:
        """Stop a running move (the arm holds), stop the reader and close the port. Idempotent."""
        if self._closed:
            return
        if self._link_up:
            self.link.on_close()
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

    @property
    def ready(self) -> bool:
        """True when a move could be checked now: state known and, framed, this host's session confirmed."""
        return self._state is not None and self.link.ready()

    def _wait_ready(self, timeout_s: float) -> None:
        with self._cond:
            ok = self.clock.wait_for(self._cond, lambda: self.ready or self.link.fatal is not None, timeout_s)
            seen = self._bytes_seen
            messages = self._messages_seen
        if self.link.fatal is not None:
            raise ArmProtocolError(self.link.fatal)
        if ok:
            return
        proto = self.protocol
        if not seen:
            raise ArmTimeoutError(
                f"no data from {self.port!r} within {timeout_s:g} s: the arm is silent "
                "(is it powered, on this port, and running its firmware?)"
            )
        if messages:
            raise ArmTimeoutError(f"{self.port!r}: {self.link.not_ready_reason()} within {timeout_s:g} s")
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
        for key, value in self._parser.stats.as_dict().items():
            self._parser_totals[key] = self._parser_totals.get(key, 0) + value
        self._parser = self.link.new_parser()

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
            if not self.dry_run:
                self.link.tick(now)

    def _receive(self, data: bytes, now: float) -> None:
        with self._cond:
            self.counters.bytes_in += len(data)
            self._bytes_seen += len(data)
            if not self._other_protocol_hint:
                # Reads may split a marker: look at a window over the chunk boundary.
                window = self._sniff + data
                self._sniff = window[-16:]
                self._other_protocol_hint = any(marker in window for marker in self.link.other_markers)
        for message in self._parser.feed(data):
            with self._cond:
                self._messages_seen += 1
                self._cond.notify_all()
            self._log(now, message)
            self.link.on_message(message, now)

    # --- what the links call ---------------------------------------------------------------------------
    def _note_firmware_time(self, firmware_ms: int, now: float) -> None:
        """A telemetry time stamp: the host − firmware offset sample (lock held)."""
        if self._last_firmware_ms is not None and firmware_ms < self._last_firmware_ms:
            self._offsets.clear()  # the firmware clock restarted: a reboot
        self._last_firmware_ms = firmware_ms
        self._offsets.append(now - firmware_ms / 1000.0)

    def _restart_clock(self) -> None:
        """The firmware rebooted: its clock starts again (lock held)."""
        self._offsets.clear()
        self._last_firmware_ms = None

    def _publish(self, state: ArmState) -> None:
        """The latest state (lock held)."""
        self._state = state
        self._history.append(state)
        self._cond.notify_all()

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
            self.link.on_link_down()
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
            self.link.on_open()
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
        per letter (framed: its ack; legacy or dry run: ``None``).

        Raises:
            ArmStateError: a letter was refused, or :meth:`stop` was called meanwhile (the letters after
                it are not sent).
        """
        stops = self._stops
        return [
            self._jog(letter, 1, rate_limited=i == 0, stops=stops)
            for i, letter in enumerate(proposal.commands)
        ]

    def jog(self, move: str, steps: int = 1) -> P.Ack | None:
        """Move ``steps`` steps in direction ``move`` (``I O U D L R``).

        Framed: one move frame, waited for until acknowledged (the ack is returned); legacy: the letter
        ``steps`` times (``None``; the dead reckoning follows it, see :meth:`wait_idle`).

        Raises:
            ArmValueError: ``move`` or ``steps`` is invalid (a ``ValueError``).
            ArmStateError: the move is refused (state unknown, stale or inconsistent; rate limit; a
                limit would clamp it; link down; stopped; rejected by the firmware).
            ArmTimeoutError: no acknowledgement after all retries.
            ArmProtocolError: the acknowledgement is of another command than the one sent.
        """
        return self._jog(move, steps, rate_limited=True, stops=self._stops)

    def stop(self) -> P.Ack | None:
        """Stop now; safe from any thread. Moves not yet written are not written; the framed arm drops
        the steps of its running move at once (its frame goes out before this waits for the answer) and
        holds. The legacy firmware cannot recall bytes it has received. Returns the stop's ack (framed)."""
        with self._cond:
            self._stops += 1
            self.counters.stops += 1
        self._log(self.clock.now(), {"kind": "stop"})
        if self.dry_run or not self._link_up:
            return None
        return self.link.stop()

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
            return self.link.idle(state)

        with self._cond:
            ok = self.clock.wait_for(self._cond, idle, timeout_s)
            if not ok:
                raise ArmTimeoutError(
                    f"the arm on {self.port!r} did not finish its moves within {timeout_s:g} s"
                )
            return self._state

    def _jog(self, move: str, steps: int, rate_limited: bool, stops: int) -> P.Ack | None:
        P.check_move(move, steps)
        with self._cond:
            try:
                if self._stops != stops:
                    raise ArmStateError(f"{NAME_OF[move]} ×{steps} not sent: the arm was stopped")
                self._check_can_move(move, steps, rate_limited)
            except ArmStateError:
                self.counters.refused += 1
                raise
            self._last_command_s = self.clock.now()
            self.counters.commands += 1
        return self.link.jog(move, steps)

    def _check_can_move(self, move: str, steps: int, rate_limited: bool) -> None:
        """Raise ArmStateError unless a move is safe now (lock held)."""
        name = f"{NAME_OF[move]} ×{steps}"
        if not self._link_up:
            raise ArmStateError(f"{name} refused: the link to {self.port!r} is down ({self._down_reason})")
        state = self._state
        if state is None:
            raise ArmStateError(f"{name} refused: the arm's state is unknown (no telemetry yet)")
        age = self.clock.now() - state.t_s
        if age > self.settings.stale_after_s:
            raise ArmStateError(
                f"{name} refused: the arm's state is {age:.2f} s old (limit {self.settings.stale_after_s} s), "
                "the setting arm.stale_after_s"
            )
        why = self.link.refusal()
        if why is not None:
            raise ArmStateError(f"{name} refused: {why}")
        gap = self.clock.now() - self._last_command_s
        min_gap = 1.0 / self.settings.max_command_rate_hz
        if rate_limited and gap < min_gap:
            raise ArmStateError(
                f"{name} refused: {gap * 1000:.0f} ms since the last command, below the rate limit's "
                f"{min_gap * 1000:.0f} ms ({self.settings.max_command_rate_hz:g} commands/s), the setting "
                "arm.max_command_rate_hz"
            )
        if state.pedals:
            raise ArmStateError(f"{name} refused: a foot pedal is pressed (pedals win)")
        clamps = self._clamps(state, move, steps)
        if clamps:
            raise ArmStateError(f"{name} refused: {self._clamp_text(clamps)}")

    def _clamps(self, state: ArmState, move: str, steps: int) -> list[str]:
        joints = self.link.joints_for_check(state)
        bits = 0
        for _ in range(steps):
            joints, b = kin.step(joints, move, self.link.variant, self.settings.geometry)
            bits |= b
        return P.limit_names(bits)

    def _clamp_text(self, clamps: list[str]) -> str:
        geometry = self.settings.geometry
        return (
            f"it would clamp at {', '.join(clamps)} "
            f"(limits: servos {geometry.servo_min_rad}…{geometry.servo_max_rad} rad, actuator "
            f"{geometry.actuator_pos_min}…{geometry.actuator_pos_max}; settings arm.geometry.servo_min_rad, "
            "servo_max_rad, actuator_pos_min, actuator_pos_max)"
        )

    def at_limit(self, moves: str) -> dict[str, str]:
        """Of the letters ``moves`` (``I O U D L R``), those whose steps from the arm's latest state
        (as many as the letter occurs: ``"OO"`` is two zoom-out steps) would clamp at a joint limit (and so
        would be refused), each with why: ``{"O": "it would clamp at actuator_min (limits: …)"}``. Empty
        while the state is unknown (every move is refused then anyway). The loop sends the rest of a
        proposal: at the end of the zoom, the tilt still goes."""
        out: dict[str, str] = {}
        with self._cond:
            state = self._state
            if state is None:
                return out
            for move in dict.fromkeys(moves):
                steps = moves.count(move)
                P.check_move(move, steps)
                clamps = self._clamps(state, move, steps)
                if clamps:
                    out[move] = self._clamp_text(clamps)
        return out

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
