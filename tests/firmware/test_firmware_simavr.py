"""The real firmware ELF in simavr: its UART on a pty opened with pyserial, pins through simavr's IRQs."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial
from ibis_wire import Ack, Link, Telemetry, encode
from support.simavr import LED_PIN, SERVO_PINS, SimulatedArm, run_firmware

pytestmark = pytest.mark.simavr

VECTORS = json.loads(
    (Path(__file__).resolve().parents[2] / "firmware/vectors/ibis_kinematics.json").read_text()
)
HOLD_WITHIN_S = 0.250
TELEMETRY_MAX_BYTES = 124  # docs/protocol.md, byte budget


@pytest.fixture
def arm(firmware, tmp_path) -> Iterator[tuple[SimulatedArm, Link]]:
    """The firmware, started after the pty is open so that nothing it sends is missed."""
    with run_firmware(tmp_path / "ibis.pty", paused=True) as sim:
        with serial.Serial(str(sim.pty_path), 115200, timeout=0.05) as port:
            link = Link(port)
            sim.start()
            link.open_session()
            yield sim, link


def expected_width_us(telemetry: Telemetry) -> dict[int, float]:
    """Pulse widths for a joint state, from docs/firmware.md (Servo library's 544..2400 us map)."""

    def us(degrees: float) -> float:
        return 544 + min(max(degrees, 0), 180) * (2400 - 544) / 180

    def servo(degrees: float) -> float:
        return min(max(degrees, 10), 170)

    return {
        SERVO_PINS["actuator"]: us(telemetry.actuator_pos),
        SERVO_PINS["top"]: us(servo(170 - math.degrees(telemetry.top_rad))),
        SERVO_PINS["bottom"]: us(servo(180 - math.degrees(telemetry.bottom_rad))),
        SERVO_PINS["base"]: us(servo(math.degrees(telemetry.base_rad))),
    }


def assert_state(telemetry: Telemetry, expected: dict, where: str) -> None:
    j = expected["joints"]
    assert telemetry.base_rad == pytest.approx(j["base_rad"], abs=1e-6), where
    assert telemetry.bottom_rad == pytest.approx(j["bottom_rad"], abs=1e-6), where
    assert telemetry.top_rad == pytest.approx(j["top_rad"], abs=2e-4), where  # 32-bit float, 4 decimals
    assert telemetry.actuator_pos == j["actuator_pos"], where
    assert telemetry.cam_mm == pytest.approx(expected["camera_point_mm"], abs=0.1), where
    assert telemetry.sight == pytest.approx(expected["sight_vector"], abs=2e-4), where
    assert telemetry.limits == expected["limits"], where


def test_boot_frame_comes_first(arm):
    _, link = arm
    first = link.bodies[0]  # the fixture opened a session after it
    assert first.startswith("B,2,ravencam-ibis/0.2.0,") and first.endswith(",-")
    assert len(first.split(",")[3]) == 2


def test_telemetry_every_20_ms_within_the_byte_budget(arm):
    sim, link = arm
    frames = [link.telemetry() for _ in range(30)]
    assert [t.frame for t in frames] == list(range(frames[0].frame, frames[0].frame + 30))
    gaps = [b.ms - a.ms for a, b in itertools.pairwise(frames)]
    assert all(19 <= g <= 21 for g in gaps), gaps
    assert sum(gaps) == pytest.approx(20 * 29, abs=2)
    assert link.bad == 0
    assert (
        max(len(line) + 1 for line in link.raw.split(b"\n") if line.startswith(b"$T")) <= TELEMETRY_MAX_BYTES
    )
    # Simulated time agrees with the firmware's millis().
    assert sim.seconds() * 1000 == pytest.approx(frames[-1].ms, abs=40)
    assert_state(frames[-1], VECTORS["forward"][0], "start pose")


def test_telemetry_keeps_its_cadence_while_the_arm_moves(arm):
    _, link = arm
    link.send("C,1,I,40")
    frames = [Telemetry.parse(link.wait_for("T,", heartbeat_s=0.1)) for _ in range(30)]
    assert link.ack(1).status == "DONE"
    assert sum(t.left > 0 for t in frames) >= 25
    gaps = [b.ms - a.ms for a, b in itertools.pairwise(frames)]
    assert all(16 <= g <= 24 for g in gaps), gaps
    assert [b.frame - a.frame for a, b in itertools.pairwise(frames)] == [1] * 29


def runs(moves: str, steps_max: int = 100) -> list[tuple[str, int]]:
    """Runs of equal moves, each at most one command long."""
    out = []
    for move, group in itertools.groupby(moves):
        n = len(list(group))
        out += [(move, min(steps_max, n - k)) for k in range(0, n, steps_max)]
    return out


@pytest.mark.parametrize("sequence", VECTORS["sequences"], ids=lambda s: s["name"])
def test_commands_move_the_arm_as_the_shared_vectors(arm, sequence):
    """Each run of equal moves is one command; after its ack the telemetry shows the vector's state,
    and the ack reports exactly the clamps the vectors record (so every limit is exercised)."""
    _, link = arm
    steps = iter(sequence["steps"])
    for seq, (move, count) in enumerate(runs(sequence["moves"]), start=1):
        expected = [next(steps) for _ in range(count)]
        clamps = 0
        for s in expected:
            clamps |= s["clamps"]
        ack, telemetry = link.command(seq, move, count)
        assert ack == Ack(seq, "CLAMP" if clamps else "DONE", count, clamps), (move, count)
        assert_state(telemetry, expected[-1], f"{sequence['name']} after {move}x{count}")


def test_pulse_widths_follow_the_commanded_angles(arm):
    sim, link = arm
    worst_us = 0.0
    for seq, (move, count) in enumerate([("I", 12), ("L", 9), ("U", 6)], start=1):
        _, telemetry = link.command(seq, move, count)
        sim.wait(0.06)  # three 20 ms pulse frames
        measured = sim.pulse_widths_us()
        for pin, width in expected_width_us(telemetry).items():
            assert measured[pin] == pytest.approx(width, abs=10.0), (move, pin)
            worst_us = max(worst_us, abs(measured[pin] - width))
    print(f"pulse widths within {worst_us:.2f} us of the commanded angles")


def test_corrupted_frames_never_move_the_arm_and_retries_move_it_once(arm):
    sim, link = arm
    start = link.telemetry()
    good = encode("C,9,D,5")
    corrupted = [good.replace(b"D", b"L", 1)]  # the original protocol's flipped bit
    for bit in range(8, (len(good) - 1) * 8):  # every single bit flip after the '$'
        copy = bytearray(good)
        copy[bit // 8] ^= 0x80 >> (bit % 8)
        corrupted.append(bytes(copy) + b"\n")
    for frame in corrupted:
        link.write(frame)
        link.pump()
    sim.wait(0.3)
    after = link.latest_telemetry()
    assert (after.base_rad, after.bottom_rad, after.top_rad, after.actuator_pos) == (
        start.base_rad,
        start.bottom_rad,
        start.top_rad,
        start.actuator_pos,
    )
    assert after.bad >= len(corrupted) // 2 and not [b for b in link.bodies if b.startswith("A,")]

    acks = []
    for _ in range(5):
        link.send("C,10,R,1")
        acks.append(link.ack(10))
    assert acks == [Ack(10, "DONE", 1, 0)] * 5
    assert link.latest_telemetry().base_rad == pytest.approx(start.base_rad - 0.02)


def test_heartbeat_loss_stops_the_servo_outputs_within_250_ms_of_simulated_time(arm):
    sim, link = arm
    link.telemetry()
    link.send("C,1,L,100")  # 2 s of steps, and no heartbeat
    ack = link.ack(1, timeout_s=3.0, heartbeat_s=None)
    assert ack.status == "HOLD" and 5 <= ack.steps <= 15
    sim.wait(0.1)
    last_host_line = sim.rx_line_cycles()[-1]
    base_widths = sim.width_changes(SERVO_PINS["base"])
    # Interrupt latency jitters a width by a few cycles; a step of 0.02 rad is 189 cycles.
    moves = [c for (_, w0), (c, w) in itertools.pairwise(base_widths) if abs(w - w0) > 100]
    # Two steps can land in one 20 ms pulse frame (millis() ticks by 1.024 ms), so compare the total.
    step_cycles = math.degrees(0.02) * (2400 - 544) / 180 * 16
    assert base_widths[-1][1] - base_widths[0][1] == pytest.approx(ack.steps * step_cycles, abs=100)
    stop_after_s = (moves[-1] - last_host_line) / sim.frequency_hz
    print(f"last servo change {stop_after_s * 1000:.1f} ms (simulated) after the last host frame")
    assert 0 < stop_after_s <= HOLD_WITHIN_S
    held = link.latest_telemetry()
    sim.wait(0.2)
    assert link.latest_telemetry().base_rad == held.base_rad
    assert sim.pulse_widths_us()[SERVO_PINS["base"]] > 0  # pulses go on: a hold, not a limp servo


def test_pedals_win_over_serial_commands(arm):
    sim, link = arm
    link.send("C,1,I,100")
    link.wait_for("T,")
    sim.set_pedal("pan_left", True)
    ack = link.ack(1)
    assert ack.status == "PEDAL"
    link.send("C,2,R,1")
    assert link.ack(2) == Ack(2, "REJ_PEDAL", 0, 0)
    sim.wait(0.5)
    pressed = link.latest_telemetry()
    assert pressed.pedals == 0x10 and pressed.left == 0
    sim.set_pedal("pan_left", False)
    sim.wait(0.1)
    released = link.latest_telemetry()
    assert released.pedals == 0
    # One pan-left step per 80 ms of simulated time while the pedal was down.
    down = [Telemetry.parse(b) for b in link.bodies if b.startswith("T,") and Telemetry.parse(b).pedals]
    down_ms = down[-1].ms - down[0].ms
    steps = round((released.base_rad - 1.57) / 0.02)
    assert down_ms / 80 - 1 <= steps <= down_ms / 80 + 2, (steps, down_ms)


def test_no_pass_of_the_loop_lasts_as_long_as_64_received_bytes(firmware, tmp_path):
    """The diagnostic build toggles the LED pin every pass; its longest high time is the longest
    pass, while idle, zooming (inverse kinematics), panning, and under a stream of frames."""
    byte_time_us = 10 / 115200 * 1e6
    with run_firmware(tmp_path / "probe.pty", paused=True, loop_probe=True) as sim:
        with serial.Serial(str(sim.pty_path), 115200, timeout=0.05) as port:
            link = Link(port)
            sim.start()
            link.open_session()
            link.telemetry()
            sim.max_high_us()
            link.send("C,1,I,20")
            link.ack(1)
            link.send("C,2,L,10")
            link.ack(2)
            link.write(b"".join(encode("H") for _ in range(40)) + encode("C,3,O,5"))
            link.ack(3)
            longest_us = sim.max_high_us()[LED_PIN]
    print(f"longest loop pass {longest_us:.0f} us = {longest_us / byte_time_us:.1f} received bytes")
    assert 0 < longest_us < 64 * byte_time_us * 0.75


def test_the_watchdog_resets_a_hung_loop(firmware, tmp_path):
    with run_firmware(tmp_path / "probe.pty", paused=True, loop_probe=True) as sim:
        with serial.Serial(str(sim.pty_path), 115200, timeout=0.05) as port:
            link = Link(port)
            sim.start()
            assert link.wait_for("B,").endswith(",01,-")  # power-on reset
            link.open_session()
            link.send("C,1,L,3")
            assert link.ack(1).status == "DONE"
            for pedal in ("A0", "A1", "A2", "A3", "A4", "A5"):
                sim.set_pedal(pedal, True)
            hung_at = sim.cycles()
            boot = link.wait_for("B,", timeout_s=3.0)
            rebooted_at = sim.cycles()
            for pedal in ("A0", "A1", "A2", "A3", "A4", "A5"):
                sim.set_pedal(pedal, False)
            assert boot.endswith(",08,-")  # watchdog reset flag, and no session: a fresh start
            assert (rebooted_at - hung_at) / sim.frequency_hz < 1.0
            after = link.latest_telemetry()
            assert after.base_rad == 1.57 and after.seq is None  # a fresh start


def test_frames_back_to_back_never_overflow_the_receive_buffer(arm):
    sim, link = arm
    link.telemetry()
    burst = b"".join(encode("H") for _ in range(60)) + encode("C,1,I,1") + encode("C,2,O,1")
    burst += b"".join(encode(f"C,{seq},{'IO'[seq % 2]},1") for seq in range(3, 9))
    link.write(burst)
    assert link.ack(8).status == "DONE"
    sim.wait(0.1)
    assert link.latest_telemetry().bad == 0  # an overflow would have cut a frame


def test_version_request_repeats_the_boot_frame(arm):
    _, link = arm  # the fixture saw the boot frame and the session's
    link.send("V")
    boot = link.wait_for("B,")
    assert boot.startswith("B,2,ravencam-ibis/0.2.0,") and boot.endswith(",1")  # and the session
