"""Run the real IBIS firmware in simavr, with its UART on a pseudo-terminal.

The firmware (``firmware/arduino/ibis/``) is built for the ATmega328P with avr-gcc and the Debian
Arduino core, and the runner (``firmware/simavr/ibis_sim.c``) is built against libsimavr; both
land in ``firmware/build/`` and are built once per test session (:func:`build_firmware`).
:func:`run_firmware` starts the firmware paced to wall-clock time and gives a
:class:`SimulatedArm`: the pty path to open with pyserial at 115200 baud, and a control channel to
the simulator for what a serial port cannot show — simulated time in CPU cycles, the foot-pedal
pins, and the servo pulse widths as the pins really toggle.

Example::

    from support.simavr import requirements_missing, run_firmware

    with run_firmware(tmp_path / "ibis.pty") as arm:
        with serial.Serial(str(arm.pty_path), 115200, timeout=1.0) as port:
            port.write(b"$C,1,I,1*F24D\\n")
            ...
        arm.set_pedal("A2", True)            # zoom-in pedal down
        widths = arm.pulse_widths_us()       # {6: ..., 9: ..., 10: ..., 11: ...}
        t = arm.cycles()                     # simulated time, 16 cycles per microsecond

Tests that use it carry ``@pytest.mark.simavr`` and skip only where
:func:`requirements_missing` names a missing Debian package.
"""

from __future__ import annotations

import fcntl
import functools
import os
import queue
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "CPU_HZ",
    "LED_PIN",
    "PEDAL_PINS",
    "SERVO_PINS",
    "FirmwareBuild",
    "SimulatedArm",
    "SimulatorError",
    "build_firmware",
    "build_host_tool",
    "requirements_missing",
    "run_firmware",
]

REPO_ROOT = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO_ROOT / "firmware"
BUILD_DIR = FIRMWARE_DIR / "build"

CPU_HZ = 16_000_000
#: Pedal name -> Arduino pin (active high), as docs/firmware.md.
PEDAL_PINS = {
    "tilt_up": "A0",
    "tilt_down": "A1",
    "zoom_in": "A2",
    "zoom_out": "A3",
    "pan_left": "A4",
    "pan_right": "A5",
}
#: Servo name -> Arduino pin.
SERVO_PINS = {"actuator": 9, "top": 10, "bottom": 11, "base": 6}
#: The LED (lit while the arm moves).
LED_PIN = 13
_WIDTH_PINS = (6, 9, 10, 11, LED_PIN)  # the runner's WIDTHS / MAXW order

_REQUIREMENTS = {
    "avr-gcc": ("gcc-avr", lambda: shutil.which("avr-gcc")),
    "avr-libc": ("avr-libc", lambda: Path("/usr/lib/avr/include/avr/io.h").exists()),
    "Arduino core": (
        "arduino-core-avr",
        lambda: Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h").exists(),
    ),
    "libsimavr headers": ("libsimavr-dev", lambda: Path("/usr/include/simavr/sim_avr.h").exists()),
    "libelf headers": ("libelf-dev", lambda: Path("/usr/include/libelf.h").exists()),
    "make": ("make", lambda: shutil.which("make")),
    "a C compiler": ("gcc", lambda: shutil.which("cc")),
}


class SimulatorError(RuntimeError):
    """The firmware build or the simulator failed; the message carries its output."""


@dataclass(frozen=True)
class FirmwareBuild:
    """Paths of the built artefacts."""

    elf: Path  # the firmware, as flashed to the Uno
    runner: Path  # the simavr runner
    host_tool: Path  # the host build of the firmware's plain C++ units


def requirements_missing() -> str | None:
    """None when the firmware can be built and simulated here, else which Debian package is missing."""
    missing = [
        f"{what} (Debian package {package})"
        for what, (package, found) in _REQUIREMENTS.items()
        if not found()
    ]
    return "missing " + ", ".join(missing) if missing else None


def _make(*targets: str, build_dir: Path = BUILD_DIR, extra_defs: str = "") -> None:
    build_dir.mkdir(parents=True, exist_ok=True)
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    # One build at a time, across processes (parallel test runs share firmware/build/).
    with open(BUILD_DIR / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        result = subprocess.run(
            [
                "make",
                "-C",
                str(FIRMWARE_DIR / "arduino"),
                f"BUILD={build_dir}",
                f"EXTRA_DEFS={extra_defs}",
                *targets,
            ],
            capture_output=True,
            text=True,
        )
    if result.returncode != 0:
        raise SimulatorError(f"make {' '.join(targets)} failed:\n{result.stdout}\n{result.stderr}")


@functools.cache
def build_host_tool() -> Path:
    """Build only the host tool (g++; no AVR toolchain needed) and return its path."""
    _make("host")
    return BUILD_DIR / "host" / "ibis_host"


@functools.cache
def build_firmware(loop_probe: bool = False) -> FirmwareBuild:
    """Build the firmware ELF, the simavr runner and the host tool (once per process).

    With `loop_probe`, the ELF is a diagnostic build (``-DIBIS_LOOP_PROBE -DIBIS_HANG_PROBE``, in
    ``firmware/build/probe/``) that toggles the LED pin at the top of every pass of its loop, so
    :meth:`SimulatedArm.max_high_us` of :data:`LED_PIN` is the longest pass, and that hangs its
    loop while all six pedals are down, for the watchdog.
    """
    _make("all", "sim", "host")
    elf = BUILD_DIR / "avr" / "ibis.elf"
    if loop_probe:
        _make("all", build_dir=BUILD_DIR / "probe", extra_defs="-DIBIS_LOOP_PROBE -DIBIS_HANG_PROBE")
        elf = BUILD_DIR / "probe" / "avr" / "ibis.elf"
    return FirmwareBuild(
        elf=elf,
        runner=BUILD_DIR / "sim" / "ibis_sim",
        host_tool=BUILD_DIR / "host" / "ibis_host",
    )


class SimulatedArm:
    """A running firmware in simavr; made by :func:`run_firmware`, valid inside its ``with``.

    Attributes:
        pty_path: the pty to open as the arm's serial port (115200 baud).
        frequency_hz: simulated CPU clock, cycles per simulated second.
    """

    def __init__(self, process: subprocess.Popen[str], pty_path: Path, frequency_hz: int) -> None:
        self.pty_path = pty_path
        self.frequency_hz = frequency_hz
        self._process = process
        self._lock = threading.Lock()
        self._replies: queue.Queue[list[str]] = queue.Queue()
        self._widths: dict[int, list[tuple[int, int]]] = {pin: [] for pin in SERVO_PINS.values()}
        self._rx_cycles: list[int] = []
        self._log: list[str] = []
        self._reader = threading.Thread(target=self._read_events, name="simavr-events", daemon=True)
        self._reader.start()

    # -- control channel -------------------------------------------------------------------------
    def _read_events(self) -> None:
        assert self._process.stdout is not None
        for line in self._process.stdout:
            fields = line.split()
            if not fields:
                continue
            with self._lock:
                if fields[0] == "W":
                    self._widths[int(fields[2])].append((int(fields[1]), int(fields[3])))
                elif fields[0] == "RX":
                    self._rx_cycles.append(int(fields[1]))
                elif fields[0] in ("T", "WIDTHS", "MAXW"):
                    self._replies.put(fields)
                else:
                    self._log.append(line.rstrip())
        self._replies.put(["EOF"])

    def _command(self, line: str) -> None:
        assert self._process.stdin is not None
        try:
            self._process.stdin.write(line + "\n")
            self._process.stdin.flush()
        except BrokenPipeError as err:
            raise SimulatorError(f"the simulator has exited; its output:\n{self.log()}") from err

    def _ask(self, line: str, timeout_s: float = 5.0) -> list[str]:
        self._command(line)
        try:
            reply = self._replies.get(timeout=timeout_s)
        except queue.Empty as err:
            raise SimulatorError(f"no answer to {line!r} within {timeout_s} s") from err
        if reply[0] == "EOF":
            raise SimulatorError(f"the simulator has exited; its output:\n{self.log()}")
        return reply

    def start(self) -> None:
        """Start a run made with ``paused=True`` (open the pty first to catch the boot frame)."""
        self._command("go")

    def cycles(self) -> int:
        """Simulated time now, in CPU cycles since reset."""
        return int(self._ask("time")[1])

    def wait(self, seconds: float, timeout_s: float = 30.0) -> None:
        """Return once `seconds` of simulated time have passed (the simulator may run slower than
        the wall clock on a busy machine, never faster)."""
        target = self.cycles() + round(seconds * self.frequency_hz)
        deadline = time.monotonic() + timeout_s
        while (now := self.cycles()) < target:
            if time.monotonic() > deadline:
                raise SimulatorError(f"simulated time stuck at cycle {now}, waiting for {target}")
            time.sleep(min(0.01, (target - now) / self.frequency_hz))

    def seconds(self, cycles: int | None = None) -> float:
        """`cycles` (default: now) as simulated seconds."""
        return (self.cycles() if cycles is None else cycles) / self.frequency_hz

    def set_pedal(self, pedal: str, pressed: bool) -> None:
        """Drive a pedal pin: a name of :data:`PEDAL_PINS` or a pin ``"A0"`` … ``"A5"``."""
        pin = PEDAL_PINS.get(pedal, pedal)
        if pin not in PEDAL_PINS.values():
            raise ValueError(f"pedal {pedal!r} is not one of {sorted(PEDAL_PINS)} or A0..A5")
        self._command(f"pin {pin} {int(pressed)}")

    def pulse_widths_us(self) -> dict[int, float]:
        """Latest pulse width on each servo pin (6, 9, 10, 11), microseconds; 0 before the first."""
        reply = self._ask("widths")
        return {
            pin: int(width) * 1e6 / self.frequency_hz
            for pin, width in zip(_WIDTH_PINS, reply[2:])
            if pin != LED_PIN
        }

    def max_high_us(self) -> dict[int, float]:
        """Longest high time of each watched pin (6, 9, 10, 11, 13) since the last call, microseconds."""
        reply = self._ask("maxwidths")
        return {pin: int(width) * 1e6 / self.frequency_hz for pin, width in zip(_WIDTH_PINS, reply[2:])}

    def width_changes(self, pin: int) -> list[tuple[int, int]]:
        """Every change of a servo pin's pulse width so far: (cycle of the falling edge, width cycles)."""
        with self._lock:
            return list(self._widths[pin])

    def rx_line_cycles(self) -> list[int]:
        """Cycles at which a ``\\n`` from the host entered the AVR's UART, in order."""
        with self._lock:
            return list(self._rx_cycles)

    def log(self) -> str:
        """What the simulator printed besides events (simavr's own messages)."""
        with self._lock:
            return "\n".join(self._log)

    def running(self) -> bool:
        return self._process.poll() is None


@contextmanager
def run_firmware(
    pty_path: Path | str, *, paused: bool = False, speed: float = 1.0, loop_probe: bool = False
) -> Iterator[SimulatedArm]:
    """Run the firmware in simavr with its UART at `pty_path` (a symlink the runner creates).

    Args:
        pty_path: where the pty appears; use a per-test path (``tmp_path / "ibis.pty"``) so that
            parallel tests never share one.
        paused: create the pty but hold the CPU at reset until :meth:`SimulatedArm.start`.
        speed: simulated seconds per wall second (1.0 = real time).
        loop_probe: run the diagnostic build of :func:`build_firmware` instead.

    Yields:
        The running :class:`SimulatedArm`; the simulator is stopped on exit.

    Raises:
        SimulatorError: the build failed, or the simulator did not come up within 10 s.
    """
    build = build_firmware(loop_probe)
    pty_path = Path(pty_path)
    process = subprocess.Popen(
        [str(build.runner), "--elf", str(build.elf), "--pty", str(pty_path), "--speed", str(speed)]
        + (["--paused"] if paused else []),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        bufsize=1,
    )
    assert process.stdout is not None
    ready: queue.Queue[str] = queue.Queue()
    preamble: list[str] = []

    def wait_ready() -> None:
        for line in process.stdout:
            if line.startswith("READY "):
                ready.put(line)
                return
            preamble.append(line.rstrip())
        ready.put("")

    waiter = threading.Thread(target=wait_ready, daemon=True)
    waiter.start()
    try:
        line = ready.get(timeout=10.0)
    except queue.Empty:
        line = ""
    if not line:
        process.kill()
        process.wait()
        raise SimulatorError("the simulator did not start:\n" + "\n".join(preamble))
    waiter.join()
    arm = SimulatedArm(process, pty_path, int(line.split()[2]))
    try:
        yield arm
    finally:
        if process.poll() is None:
            try:
                arm._command("quit")
            except SimulatorError:
                pass
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if process.stdin:
            process.stdin.close()
        if pty_path.is_symlink() and not os.path.exists(os.readlink(pty_path)):
            pty_path.unlink()
