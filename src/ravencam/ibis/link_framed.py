"""The framed protocol's link (ravencam's firmware, docs/protocol.md) behind :class:`~ravencam.ibis.driver.ArmDriver`.

- **Session.** Each opening of the port is one host session: after the first checked frame the link
  sends ``N,<session>`` (a random 1…65535), and no move goes out until the firmware's boot frame echoes
  that session. The firmware then forgets every acknowledgement of earlier hosts, so a sequence number
  of this session can never be answered with another host's acknowledgement.
- **Moves** wait for their acknowledgement, resent with the same sequence number (never executed twice)
  at most ``retries`` times; the acknowledgement must name the move and steps that were sent.
- **Heartbeat** every ``heartbeat_s`` while a move runs; on close a running move is stopped.
"""

from __future__ import annotations

import secrets
import time

from ravencam.errors import ArmError, ArmProtocolError, ArmStateError, ArmTimeoutError
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis import timing as T
from ravencam.ibis.state import ArmState
from ravencam.moves import NAME_OF

__all__ = ["FramedLink"]

_SESSION_TRIES = 3  # N frames sent before the link asks V which firmware it talks to


class FramedLink:
    """One framed arm behind a driver; every method runs with the driver's lock as documented."""

    name = "framed"
    variant = kin.RAVENCAM
    other_markers = (b"IBIS init", b"Time: ")  # the legacy firmware's output

    def __init__(self, driver) -> None:
        self.d = driver
        self.boot: P.Boot | None = None
        self.fatal: str | None = None  # a firmware this driver cannot command
        self._seq = 0
        self._acks: dict[int, P.Ack] = {}
        self._awaited: set[int] = set()
        self._move_running = False
        self._session = 0
        self._confirmed = False
        self._session_sent_s: float | None = None
        self._session_tries = 0
        self._version_asked = False

    # --- life cycle (driver lock held) -----------------------------------------------------------------
    def new_parser(self) -> P.FramedParser:
        return P.FramedParser()

    def on_open(self) -> None:
        """A port opening (first or reconnect): a new host session."""
        self._acks.clear()
        self._session = secrets.randbelow(P.MAX_SESSION) + 1
        self._confirmed = False
        self._session_sent_s = None
        self._session_tries = 0
        self._version_asked = False

    def on_link_down(self) -> None:
        self._move_running = False
        self._confirmed = False

    def on_close(self) -> None:
        with self.d._cond:
            state = self.d._state
            running = self._move_running or bool(state and state.steps_left)
        if running and self._confirmed:
            try:
                self.d._write(P.encode_stop(self._next_seq()), "stop")
            except ArmError:
                pass  # the link is gone; the firmware's heartbeat hold stops the move

    joints_source = None  # reported by the firmware

    @property
    def firmware_name(self) -> str | None:
        return self.boot.firmware if self.boot else None

    def ready(self) -> bool:
        return self.d.dry_run or (self._confirmed and self.fatal is None)

    def not_ready_reason(self) -> str:
        if self.boot is not None and self.boot.session is None and self.boot.protocol < P.PROTOCOL_VERSION:
            return self._old_firmware()
        return (
            f"the arm did not confirm this host's session (frame N,{self._session} sent "
            f"{self._session_tries} times, no boot frame echoing it)"
        )

    def _old_firmware(self) -> str:
        b = self.boot
        return (
            f"the firmware speaks protocol version {b.protocol} ({b.firmware}); this ravencam needs version "
            f"{P.PROTOCOL_VERSION}, whose acknowledgements name their command and host session: update the "
            "firmware (make -C firmware/arduino flash, docs/firmware.md)"
        )

    # --- messages (reader thread) ----------------------------------------------------------------------
    def on_message(self, m, now: float) -> None:
        d = self.d
        if isinstance(m, P.Telemetry):
            geometry = d.settings.geometry
            joints = kin.Joints(
                m.base_rad, m.bottom_rad, m.top_rad, m.actuator_pos,
                float(kin.actuator_z_in(m.actuator_pos, geometry)),
            )  # fmt: skip
            pose = kin.pose_of_telemetry(m.base_rad, m.camera_mm, m.sight, geometry)
            with d._cond:
                d._note_firmware_time(m.time_ms, now)
                if m.steps_left == 0:
                    self._move_running = False
                d._publish(ArmState(now, m.time_ms, pose, joints, m.limits, m.pedals, m.steps_left, m))
            self._open_session(now)
        elif isinstance(m, P.Ack):
            with d._cond:
                if m.seq in self._awaited:  # a late duplicate of a retried ack is dropped
                    self._acks[m.seq] = m
                    d._cond.notify_all()
        elif isinstance(m, P.Boot):
            with d._cond:
                self.boot = m
                if m.session is None:  # a reset (or V before our N): the clock and the session start over
                    d._restart_clock()
                    self._confirmed = False
                    self._session_sent_s = None
                    self._session_tries = 0
                if m.protocol < P.PROTOCOL_VERSION or (
                    m.session is None and m.protocol != P.PROTOCOL_VERSION
                ):
                    if self.fatal is None:
                        self.fatal = self._old_firmware()
                        d._warn(self.fatal)
                elif m.session == self._session:
                    if not self._confirmed:
                        d.counters.sessions += 1
                    self._confirmed = True
                d._cond.notify_all()
            if m.session is None:
                self._open_session(now)

    def _open_session(self, now: float) -> None:
        """Send N once a checked frame came (so it never reaches a legacy arm, to which its CRC's
        letters would be moves), and again every ``ack_timeout_s`` until confirmed."""
        d = self.d
        with d._cond:
            due = (
                not d.dry_run
                and not self._confirmed
                and self.fatal is None
                and (self._session_sent_s is None or now - self._session_sent_s >= d.settings.ack_timeout_s)
            )
            if not due:
                return
            if self._session_tries >= _SESSION_TRIES:
                ask_version = not self._version_asked
                self._version_asked = True
                frame = P.encode_version() if ask_version else None
            else:
                self._session_tries += 1
                frame = P.encode_session(self._session)
            self._session_sent_s = now
        if frame is None:
            return
        try:
            d._write(frame, None)
        except ArmError:
            pass  # the reader sees the link go down

    def tick(self, now: float) -> None:
        """Heartbeats while a move runs, session retries (reader thread)."""
        d = self.d
        with d._cond:
            state = d._state
            running = self._move_running or bool(state and state.steps_left)
        if running and now - d._last_tx_s >= d.settings.heartbeat_s:
            try:
                d._write(P.encode_heartbeat(), None)
            except ArmError:
                pass  # the reader sees the link go down
        if not self._confirmed and self._session_sent_s is not None:
            self._open_session(now)

    # --- checks (driver lock held) ---------------------------------------------------------------------
    def refusal(self) -> str | None:
        if self.fatal is not None:
            return self.fatal
        if not self.d.dry_run and not self._confirmed:
            return f"the arm has not confirmed this host's session yet ({self.not_ready_reason()})"
        return None

    def joints_for_check(self, state) -> kin.Joints:
        return state.joints

    def idle(self, state) -> bool:
        return state.steps_left == 0

    # --- commands --------------------------------------------------------------------------------------
    def jog(self, move: str, steps: int) -> P.Ack | None:
        d = self.d
        seq = self._next_seq()
        # The ack comes when the move ends: (steps − 1) further steps, one every step period.
        timeout_s = d.settings.ack_timeout_s + (steps - 1) * T.STEP_PERIOD_S
        with d._cond:
            self._move_running = True
        try:
            ack = self._exchange(P.encode_move(seq, move, steps), seq, timeout_s, f"{move}×{steps}")
        finally:
            with d._cond:
                self._move_running = False
        if ack is None:
            return None
        if ack.rejected:
            if ack.status == "REJ_SESSION":
                with d._cond:
                    self._confirmed = False  # the arm rebooted under us: open a new session
                    self._session_sent_s = None
            raise ArmStateError(f"{NAME_OF[move]} ×{steps} rejected by the arm: {ack.status}")
        return ack

    def stop(self) -> P.Ack | None:
        seq = self._next_seq()
        return self._exchange(P.encode_stop(seq), seq, self.d.settings.ack_timeout_s, "stop")

    def _next_seq(self) -> int:
        with self.d._cond:
            self._seq = (self._seq + 1) & P.MAX_SEQ
            return self._seq

    @staticmethod
    def _matches(ack: P.Ack, move: str, steps: int) -> bool:
        if ack.rejected:  # nothing moved; the firmware echoes what it could read
            return ack.move in (move, "-")
        return ack.move == move and ack.steps == steps

    def _exchange(self, frame: bytes, seq: int, timeout_s: float, what: str) -> P.Ack | None:
        """Write ``frame`` and wait for the ack of ``seq``, resending the same frame up to ``retries``;
        the ack must name the command sent."""
        d = self.d
        if d.dry_run:
            d._write(frame, what)
            return None
        move, steps = ("S", 0) if what == "stop" else (what[0], int(what.split("×")[1]))
        with d._cond:
            self._awaited.add(seq)
        try:
            for attempt in range(1 + d.settings.retries):
                if attempt:
                    with d._cond:
                        d.counters.retries += 1
                t0 = time.perf_counter()
                d._write(frame, what if not attempt else f"{what} (retry {attempt})")
                with d._cond:
                    got = d.clock.wait_for(d._cond, lambda: seq in self._acks or not d._link_up, timeout_s)
                    if not d._link_up:
                        raise ArmStateError(f"{what} interrupted: the link to {d.port!r} went down")
                    if got:
                        # Wall time, so the figure means the same with a manual clock.
                        d.counters.round_trips_s.append(time.perf_counter() - t0)
                        ack = self._acks.pop(seq)
                        if not self._matches(ack, move, steps):
                            d.counters.ack_mismatches += 1
                            raise ArmProtocolError(
                                f"the arm acknowledged seq {seq} as {ack.move}×{ack.steps} ({ack.status}), "
                                f"but {what} was sent: the acknowledgement is of another command, so "
                                "whether the move ran is unknown; moves stop until the port is reopened"
                            )
                        return ack
        except ArmProtocolError as err:
            with d._cond:
                self.fatal = str(err)
            raise
        finally:
            with d._cond:
                self._awaited.discard(seq)
                self._acks.pop(seq, None)
        with d._cond:
            d.counters.ack_timeouts += 1
        raise ArmTimeoutError(
            f"no acknowledgement of {what} (seq {seq}) from {d.port!r} after "
            f"{1 + d.settings.retries} tries of {timeout_s:g} s"
        )
