"""An IBIS arm simulator: the kinematics, limits and step sizes of the arm behind either firmware.

:class:`ArmSimulator` is the arm: bytes in with :meth:`~ArmSimulator.receive`, bytes out with
:meth:`~ArmSimulator.poll`, time from an injected clock. Two personalities:

- ``framed``: ravencam's firmware (docs/protocol.md, version 2): checked frames read with
  :class:`~ravencam.ibis.protocol.HostFrameParser` (the firmware's own rules), host sessions (``N``),
  acks that name their command, telemetry at 50 Hz, a repeated sequence number (of the running move or
  the last four commands of the session) never executed again, heartbeat hold after 200 ms of host
  silence; its timings are :mod:`ravencam.ibis.timing`'s;
- ``legacy``: the original IBIS firmware at 9600 baud, quirks included: the state starts at z = 0 while
  the actuator is sent to 40, the actuator position is an ``int``, the inverse kinematics uses ``atan``,
  telemetry is printed with two decimals, one block per loop with noise lines around it.

Faults on request: dropped, garbled and bit-flipped output bytes, stalls, reboots (mid-block too) with a
configurable delay. Two ways to reach it: :class:`PtyServer` serves it on a pseudo-terminal behind a
stable symlink (an unplug removes the pty, a replug makes a new one), and :func:`serve_url` registers
it for the pyserial URL ``ibissim://NAME`` (handled by ``ravencam.ibis.urlhandler``) for in-process use.
:class:`PtyServer` never replaces a file that is not a link, nor another live simulator's link.
"""

from __future__ import annotations

import errno
import math
import os
import random
import select
import threading
import tty
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from pathlib import Path

from ravencam.config.arm import ArmGeometry
from ravencam.errors import ArmConnectionError, ArmLinkError, ArmValueError
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis import timing as T
from ravencam.ibis.clock import Clock, MonotonicClock
from ravencam.ibis.legacy import BANNER, LegacyTelemetry, format_legacy_block

__all__ = [
    "Faults",
    "ArmSimulator",
    "PtyServer",
    "InMemoryPort",
    "serve_url",
    "lookup_url",
    "close_url",
    "LEGACY_ECHOES",
]

FIRMWARE = "ravencam-ibis-sim/0.2.0"
_EPS_S = 1e-9  # times add up in floats here, in integer milliseconds on the AVR

# Pedals step in this order when several are pressed (docs/protocol.md); a step every 80 ms on ours,
# once per loop on the original.
PEDAL_ORDER = ((0x04, "I"), (0x08, "O"), (0x01, "U"), (0x02, "D"), (0x10, "L"), (0x20, "R"))
PEDAL_PERIOD_S = {"framed": T.PEDAL_PERIOD_S, "legacy": T.LEGACY_PEDAL_PERIOD_S}

# What the original prints for each executed command, after the block's six fields.
LEGACY_ECHOES = {
    "I": ("xIn", "bottomServoMove", "topServoMove"),
    "O": ("xOut", "bottomServoMove", "topServoMove"),
    "U": ("yUp", "bottomServoMove", "topServoMove"),
    "D": ("yDown", "bottomServoMove", "topServoMove"),
    "L": ("zLeft", "baseServoMove"),
    "R": ("zRight", "baseServoMove"),
}


@dataclass
class Faults:
    """Faults applied to a byte stream, each byte independently (probabilities per byte)."""

    drop: float = 0.0
    garble: float = 0.0
    flip: float = 0.0
    stalled: bool = False
    seed: int = 0
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)

    def apply(self, data: bytes) -> bytes:
        if not (self.drop or self.garble or self.flip):
            return data
        out = bytearray()
        for byte in data:
            u = self.rng.random()
            if u < self.drop:
                continue
            if u < self.drop + self.garble:
                byte = self.rng.randrange(256)
            elif u < self.drop + self.garble + self.flip:
                byte ^= 1 << self.rng.randrange(8)
            out.append(byte)
        return bytes(out)


class ArmSimulator:
    """A simulated IBIS arm behind one of the two firmwares; thread-safe, time from ``clock``.

    Args:
        protocol: ``"framed"`` (ravencam firmware) or ``"legacy"`` (original firmware).
        clock: where time comes from; tests pass a :class:`~ravencam.ibis.clock.ManualClock`.
        reboot_delay_s: silence between a (re)boot and the banner (the Uno's bootloader: 1–2 s).
        period_s: loop period; default 0.02 s framed (50 Hz), 0.14 s legacy (a block at 9600 baud).
        faults: applied to the arm's output; ``inbound``: applied to the bytes it receives.
    """

    def __init__(
        self,
        protocol: str = "framed",
        clock: Clock | None = None,
        geometry: ArmGeometry = ArmGeometry(),
        reboot_delay_s: float = 1.5,
        period_s: float | None = None,
        faults: Faults | None = None,
        inbound: Faults | None = None,
    ) -> None:
        if protocol not in ("framed", "legacy"):
            raise ArmValueError(f"unknown arm protocol {protocol!r}; expected 'framed' or 'legacy'")
        self.protocol = protocol
        self.clock = clock or MonotonicClock()
        self.geometry = geometry
        self.variant = kin.ORIGINAL if protocol == "legacy" else kin.RAVENCAM
        self.reboot_delay_s = reboot_delay_s
        default_period_s = T.LEGACY_LOOP_PERIOD_S if protocol == "legacy" else T.TELEMETRY_PERIOD_S
        self.period_s = period_s if period_s is not None else default_period_s
        self.faults = faults or Faults()  # on what the arm sends (and its stall switch)
        self.inbound = inbound or Faults()  # on what the arm receives
        self.executed: list[str] = []  # every command letter the arm carried out, in order
        self.boots = 0
        self.pedals = 0
        self._lock = threading.RLock()
        self._personality = _Legacy(self) if protocol == "legacy" else _Framed(self)
        self.reboot()

    # --- the arm ---------------------------------------------------------------------------------------
    @property
    def joints(self) -> kin.Joints:
        with self._lock:
            return self._joints

    def reboot(self, mid_block: bool = False) -> None:
        """Reset the arm: joints back to the start pose, silent for ``reboot_delay_s``, then the banner.

        ``mid_block``: the reset cuts the output in the middle of a telemetry message.
        """
        with self._lock:
            cut = self._personality.partial_message() if mid_block and self.boots else b""
            self._pending_out = bytearray(cut)
            self._joints = kin.start_joints(self.variant, self.geometry)
            self._boot_s = self.clock.now()
            self._booted = False
            self._next_loop_s = self._boot_s + self.reboot_delay_s
            self._next_step_s = math.inf
            self._next_pedal_s = math.inf if not self.pedals else self._next_loop_s
            self.boots += 1
            self._personality.reset()

    def stall(self, stalled: bool = True) -> None:
        """Hang (no output, no command handling) or resume."""
        with self._lock:
            self.faults.stalled = stalled
            if not stalled:
                self._next_loop_s = max(self._next_loop_s, self.clock.now())

    def move(self, command: str) -> int:
        """Carry out one command letter on the joints; the limit bits of the clamps it made."""
        with self._lock:
            self._joints, clamps = kin.step(self._joints, command, self.variant, self.geometry)
            self.executed.append(command)
            return clamps

    def press_pedals(self, bits: int) -> None:
        """Hold down the pedals of ``bits`` (docs/protocol.md pedal bits; 0 releases them all)."""
        with self._lock:
            self._advance(self.clock.now())
            was, self.pedals = self.pedals, bits
            if bits and not was:
                self._personality.pedal_pressed()
                self._next_pedal_s = self.clock.now()
            elif not bits:
                self._next_pedal_s = math.inf

    # --- the wire --------------------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Bytes from the host, arriving at the clock's now."""
        with self._lock:
            self._advance(self.clock.now())
            if self.faults.stalled or not self._booted:
                return  # a hung loop or the bootloader: nothing is read (the Uno's buffer drops it)
            self._personality.receive(self.inbound.apply(data))

    def poll(self) -> bytes:
        """Everything the arm has sent up to the clock's now (faults applied)."""
        with self._lock:
            self._advance(self.clock.now())
            out, self._pending_out = bytes(self._pending_out), bytearray()
            return self.faults.apply(out)

    def _advance(self, now: float) -> None:
        """Run the firmware's loop, its move steps and pedal steps, in time order, up to ``now``."""
        if self.faults.stalled:
            return
        while True:
            t = min(self._next_loop_s, self._next_step_s, self._next_pedal_s)
            if t > now:
                return
            if t == self._next_step_s:
                self._next_step_s = math.inf
                self._personality.step_due(t)
            elif t == self._next_pedal_s:
                self._next_pedal_s = t + PEDAL_PERIOD_S[self.protocol]
                if self._booted:
                    for bit, letter in PEDAL_ORDER:
                        if self.pedals & bit:
                            self.move(letter)
            else:
                if not self._booted:
                    self._booted = True
                    self._pending_out += self._personality.banner()
                else:
                    self._pending_out += self._personality.loop(t)
                self._next_loop_s = t + self.period_s


class _Legacy:
    """The original firmware: one text block per loop, then at most one queued command executed."""

    def __init__(self, sim: ArmSimulator) -> None:
        self.sim = sim
        self.queue: deque[str] = deque()

    def reset(self) -> None:
        self.queue.clear()

    def pedal_pressed(self) -> None:
        pass  # the original reads its pedals every loop; nothing to interrupt

    def step_due(self, at_s: float) -> None:
        pass  # the original has no multi-step moves

    def banner(self) -> bytes:
        return (BANNER + "\r\n").encode("ascii")

    def receive(self, data: bytes) -> None:
        # The 64-byte receive buffer of the Uno: what does not fit is lost.
        for byte in data:
            letter = chr(byte)
            if letter in kin.COMMANDS and len(self.queue) < 64:
                self.queue.append(letter)

    def _telemetry(self, loop_s: float) -> LegacyTelemetry:
        j = self.sim._joints
        pose = kin.forward(j.z_in, j.top_rad, j.bottom_rad, self.sim.geometry)
        # millis() counts from the sketch's start, after the bootloader's silence
        time_ms = int(round((loop_s - self.sim._boot_s - self.sim.reboot_delay_s) * 1000))
        return LegacyTelemetry(
            time_ms,
            j.base_rad,
            (float(pose.camera_in[0]), float(pose.camera_in[1])),
            (float(pose.sight[0]), float(pose.sight[1])),
        )

    def loop(self, loop_s: float) -> bytes:
        block = self._telemetry(loop_s)
        echoes: tuple[str, ...] = ()
        if self.queue:
            letter = self.queue.popleft()
            self.sim.move(letter)
            echoes = LEGACY_ECHOES[letter]
        return format_legacy_block(block, before=("kinUpdate",), after=echoes)

    def partial_message(self) -> bytes:
        whole = format_legacy_block(self._telemetry(self.sim.clock.now()))
        return whole[: len(whole) // 2]


def _fixed(value: float, decimals: int) -> float:
    # The firmware's TextWriter::fixed rounds half away from zero.
    scale = 10**decimals
    return math.copysign(math.floor(abs(value) * scale + 0.5) / scale, value)


@dataclass
class _Move:
    """The running move of the framed firmware."""

    seq: int
    letter: str
    left: int
    requested: int = 0
    done: int = 0
    limits: int = 0


class _Framed:
    """Ravencam's firmware (docs/protocol.md): checked frames in, boot/ack/telemetry frames out."""

    def __init__(self, sim: ArmSimulator) -> None:
        self.sim = sim

    def reset(self) -> None:
        self.parser = P.HostFrameParser()  # the firmware's own frame rules, bad frames counted
        self.frame_no = 0
        self.ended: OrderedDict[int, bytes] = OrderedDict()  # seq → ack of the last ended/rejected
        self.accepted_seq: int | None = None  # the last C accepted (telemetry `seq`)
        self.session: int | None = None  # the host session of the last N frame
        self.move: _Move | None = None
        self.last_host_s = -math.inf

    @property
    def bad(self) -> int:
        return self.parser.dropped

    def banner(self) -> bytes:
        return self.banner_frame()

    def pedal_pressed(self) -> None:
        self._end_move("PEDAL")

    # --- host frames -----------------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        for message in self.parser.feed(data):
            self._host_frame(message)

    def _host_frame(self, f: P.HostFrame) -> None:
        self.last_host_s = self.sim.clock.now()
        if f.kind == "H":
            return
        if f.kind == "V":
            self.sim._pending_out += self.banner_frame()
            return
        if f.kind == "N":
            # A new host: its sequence numbers start again, so nothing of the last host is a retry.
            self._end_move("STOP")
            self.ended.clear()
            self.accepted_seq = None
            self.session = f.seq
            self.sim._pending_out += self.banner_frame()
            return
        seq = f.seq
        command = "S" if f.kind == "S" else (f.move or "-")
        if self.session is None:
            self.sim._pending_out += P.format_ack(P.Ack(seq, "REJ_SESSION", 0, 0, command, f.steps))
            return
        # A retry is never executed: of the running move it gets no answer now (its ack comes when it
        # ends), of a remembered command of this session its acknowledgement again.
        if self.move is not None and seq == self.move.seq:
            return
        if seq in self.ended:
            self.sim._pending_out += self.ended[seq]
            return
        if f.reject:
            return self._ack(seq, f.reject, 0, 0, command, f.steps)
        if f.kind == "C" and self.sim.pedals:
            return self._ack(seq, "REJ_PEDAL", 0, 0, command, f.steps)
        if f.kind == "S":
            self._end_move("STOP")
            return self._ack(seq, "DONE", 0, 0, "S", 0)
        self._end_move("SUPER")
        self.accepted_seq = seq
        self.move = _Move(seq, f.move, f.steps, f.steps)
        self._take_step(self.sim.clock.now())

    def banner_frame(self) -> bytes:
        return P.format_boot(P.Boot(P.PROTOCOL_VERSION, FIRMWARE, 0x02, self.session))

    def _ack(self, seq: int, status: str, done: int, limits: int, move: str, steps: int) -> None:
        ack = P.format_ack(P.Ack(seq, status, done, limits, move, steps))
        self.ended[seq] = ack
        self.ended.move_to_end(seq)
        while len(self.ended) > T.ACK_HISTORY:
            self.ended.popitem(last=False)
        self.sim._pending_out += ack

    def _end_move(self, status: str) -> None:
        if self.move is not None:
            m, self.move = self.move, None
            self.sim._next_step_s = math.inf
            self._ack(m.seq, status, m.done, m.limits, m.letter, m.requested)

    def _take_step(self, at_s: float) -> None:
        m = self.move
        m.limits |= self.sim.move(m.letter)
        m.done += 1
        m.left -= 1
        if m.left == 0:
            self._end_move("CLAMP" if m.limits else "DONE")
        else:
            self.sim._next_step_s = at_s + T.STEP_PERIOD_S

    # --- the loop --------------------------------------------------------------------------------------
    def step_due(self, at_s: float) -> None:
        """A further step of the running move is due at ``at_s``, unless the heartbeat was lost."""
        if self.move is None:
            return
        if at_s - self.last_host_s >= T.HEARTBEAT_TIMEOUT_S - _EPS_S:
            self._end_move("HOLD")
            return
        self._take_step(at_s)

    def heartbeat_check(self, at_s: float) -> None:
        if self.move is not None and at_s - self.last_host_s >= T.HEARTBEAT_TIMEOUT_S - _EPS_S:
            self._end_move("HOLD")

    def telemetry(self, loop_s: float) -> P.Telemetry:
        sim = self.sim
        j = sim._joints
        pose = kin.arm_pose(j, sim.geometry)
        return P.Telemetry(
            frame=self.frame_no,
            time_ms=int(round((loop_s - sim._boot_s - sim.reboot_delay_s) * 1000)),
            base_rad=_fixed(j.base_rad, 4),
            bottom_rad=_fixed(j.bottom_rad, 4),
            top_rad=_fixed(j.top_rad, 4),
            actuator_pos=int(j.actuator_pos),
            z_mm=_fixed(j.z_in * kin.MM_PER_INCH, 1),
            camera_mm=tuple(_fixed(float(c), 1) for c in pose[0]),
            sight=tuple(_fixed(float(c), 4) for c in pose[1]),
            limits=kin.limits_now(j, sim.geometry),
            pedals=sim.pedals,
            last_seq=self.accepted_seq,
            steps_left=self.move.left if self.move else 0,
            bad_frames=self.bad & 0xFFFF,
        )

    def loop(self, loop_s: float) -> bytes:
        self.heartbeat_check(loop_s)
        out = P.format_telemetry(self.telemetry(loop_s))
        self.frame_no = (self.frame_no + 1) & 0xFFFF
        return out

    def partial_message(self) -> bytes:
        whole = P.format_telemetry(self.telemetry(self.sim.clock.now()))
        return whole[: len(whole) // 2]


class PtyServer:
    """Serves an :class:`ArmSimulator` on a pseudo-terminal reachable at ``link_path`` (a symlink).

    The path stays the same across :meth:`unplug` / :meth:`replug`, the pty behind it does not, as a USB
    serial device that comes back under the same udev name. A daemon thread moves the bytes.
    """

    def __init__(self, sim: ArmSimulator, link_path: str | os.PathLike, poll_s: float = 0.002) -> None:
        self.sim = sim
        self.link_path = Path(link_path)
        self.poll_s = poll_s
        self.replugs = 0
        self.rounds = 0  # serve-loop passes, so a test can wait for one after advancing its clock
        self.bytes_written = 0  # to the current pty (reset by a replug)
        self._lock = threading.Lock()
        self._fds: tuple[int, int] | None = None
        self._retired: list[int] = []  # fds of an unplugged pty, closed by the serve thread
        self._tty_name: str | None = None  # the pty our link points to
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def path(self) -> str:
        return str(self.link_path)

    def __enter__(self) -> PtyServer:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        self._plug()
        self._thread = threading.Thread(target=self._serve, name=f"ibis-sim {self.link_path}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._unplug()
        self._close_retired()

    def unplug(self) -> None:
        """Pull the cable: the pty disappears (the host's reads fail) and so does the symlink."""
        self._unplug()

    def replug(self) -> None:
        """Plug it back: a new pty behind the same path, and the arm boots again (USB power-cycles it)."""
        self.sim.reboot()
        self._plug()
        self.replugs += 1

    def _check_link_free(self) -> None:
        """Refuse a path that is not ours to replace: a file that is not a link (someone's data), or the
        link of another live simulator (a pty that still exists). A dangling link is a dead one's."""
        path = self.link_path
        if path.is_symlink():
            target = os.readlink(path)
            if target == self._tty_name or not os.path.exists(target):
                return
            from ravencam.ibis.ports import describe_holders, port_holders

            holders = port_holders(target, locks=False)
            who = f", held open by {describe_holders(holders)}" if holders else ""
            raise ArmLinkError(
                f"{str(path)!r} is the link of another live simulated arm (→ {target}{who}): refusing to take "
                "it over; stop that one, or give another --link"
            )
        if path.exists():
            kind = "a folder" if path.is_dir() else "a regular file" if path.is_file() else "not a link"
            raise ArmLinkError(
                f"{str(path)!r} exists and is {kind}, not a simulator's link: refusing to replace it; "
                "give another --link"
            )

    def _plug(self) -> None:
        self.link_path.parent.mkdir(parents=True, exist_ok=True)
        self._check_link_free()
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: the host sees the arm's bytes as sent
        os.set_blocking(master, False)
        tmp = self.link_path.with_name(f"{self.link_path.name}.new-{os.getpid()}-{id(self)}")
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.link_path)
        with self._lock:
            self._fds = (master, slave)
            self._tty_name = os.ttyname(slave)
            self.bytes_written = 0

    def _unplug(self) -> None:
        # The serve thread may be inside select() or read() on these fds: closing them here would let
        # a replug reuse their numbers under it (it once read the new slave and hung). It closes them
        # itself between passes; until then the host's reads fail anyway, the slave having no path.
        with self._lock:
            fds, self._fds = self._fds, None
            if fds is not None:
                self._retired.extend(fds)
        # Only our own link goes: another simulator may have replaced a dangling one meanwhile.
        if fds is not None and self.link_path.is_symlink() and os.readlink(self.link_path) == self._tty_name:
            self.link_path.unlink()
        if self._thread is None or not self._thread.is_alive():
            self._close_retired()

    def _close_retired(self) -> None:
        with self._lock:
            fds, self._retired = self._retired, []
        for fd in fds:
            os.close(fd)

    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                master = self._fds[0] if self._fds else None
                retired = bool(self._retired)
            if retired:
                self._close_retired()  # the host sees EOF / EIO from here on: the cable is out
            if master is None:
                self._stop.wait(self.poll_s)
                self.rounds += 1
                continue
            try:
                poller = select.poll()  # not select(): fds above 1024 in a long test session
                poller.register(master, select.POLLIN)
                if poller.poll(self.poll_s * 1000.0):
                    self.sim.receive(os.read(master, 4096))
                out = self.sim.poll()
                if out:
                    self.bytes_written += os.write(master, out)
            except BlockingIOError:
                pass  # nobody reads the port: the arm's output is lost, as on a real USB link
            except OSError as err:
                if err.errno not in (errno.EBADF, errno.EIO):
                    raise
                # EIO: no host has the port open (poll() keeps reporting the hang-up); do not spin
                self._stop.wait(self.poll_s)
            self.rounds += 1


class InMemoryPort:
    """The arm's end of an in-process link (``ibissim://NAME``): the host pulls output, pushes input."""

    def __init__(self, sim: ArmSimulator) -> None:
        self.sim = sim
        self.plugged = True

    def write(self, data: bytes) -> None:
        self._check()
        self.sim.receive(data)

    def read_available(self) -> bytes:
        self._check()
        return self.sim.poll()

    def unplug(self) -> None:
        self.plugged = False

    def replug(self) -> None:
        self.sim.reboot()
        self.plugged = True

    def _check(self) -> None:
        if not self.plugged:
            raise ArmConnectionError("the simulated arm was unplugged")


_REGISTRY: dict[str, InMemoryPort] = {}
_REGISTRY_LOCK = threading.Lock()


def serve_url(sim: ArmSimulator, name: str) -> str:
    """Register ``sim`` under ``name``; returns the URL ``ibissim://NAME`` for the driver."""
    with _REGISTRY_LOCK:
        _REGISTRY[name] = InMemoryPort(sim)
    return f"ibissim://{name}"


def lookup_url(url: str) -> InMemoryPort:
    """The registered port of an ``ibissim://NAME`` URL.

    Raises:
        ArmConnectionError: no simulator is registered under that name.
    """
    name = url.split("://", 1)[1].split("?", 1)[0] if "://" in url else url
    with _REGISTRY_LOCK:
        try:
            return _REGISTRY[name]
        except KeyError:
            known = ", ".join(sorted(_REGISTRY)) or "none"
            raise ArmConnectionError(
                f"no simulated arm is registered as {url!r} (registered: {known}); "
                "start one with ravencam.ibis.sim.serve_url"
            ) from None


def close_url(url: str) -> None:
    """Forget the simulator registered for ``url``."""
    name = url.split("://", 1)[1] if "://" in url else url
    with _REGISTRY_LOCK:
        _REGISTRY.pop(name, None)
