"""The simulator's firmware personalities, byte for byte, on a manual clock (no transport)."""

from __future__ import annotations

import pytest

from ravencam.errors import ArmError
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis.clock import ManualClock
from ravencam.ibis.legacy import LegacyBanner, LegacyParser, LegacyTelemetry
from ravencam.ibis.sim import ArmSimulator, Faults


@pytest.fixture
def framed():
    clock = ManualClock()
    sim = ArmSimulator("framed", clock, reboot_delay_s=0.1)
    clock.advance(0.1)
    parser = P.FramedParser()
    boot = parser.feed(sim.poll())
    assert boot == [P.Boot(2, "ravencam-ibis-sim/0.2.0", 0x02)]
    sim.receive(P.encode_session(7))  # a host session: before it, nothing runs
    assert parser.feed(sim.poll()) == [P.Boot(2, "ravencam-ibis-sim/0.2.0", 0x02, 7)]

    def exchange(*frames: bytes, advance_s: float = 0.0) -> list:
        for f in frames:
            sim.receive(f)
        clock.advance(advance_s)
        return [m for m in parser.feed(sim.poll()) if not isinstance(m, P.Telemetry)]

    return sim, clock, exchange


def test_retries_of_the_running_move_and_the_last_four_commands_never_execute(framed):
    sim, _, exchange = framed
    for seq in range(1, 6):
        assert exchange(P.encode_move(seq, "L")) == [P.Ack(seq, "DONE", 1, 0, "L", 1)]
    acks = exchange(*(P.encode_move(seq, "R") for seq in (2, 3, 4, 5, 1)))
    # 2…5 are remembered and only acknowledged again; 1 fell out of the four and runs as new
    assert acks == [P.Ack(2, "DONE", 1, 0, "L", 1), P.Ack(3, "DONE", 1, 0, "L", 1), P.Ack(4, "DONE", 1, 0, "L", 1),
                    P.Ack(5, "DONE", 1, 0, "L", 1), P.Ack(1, "DONE", 1, 0, "R", 1)]  # fmt: skip
    assert sim.executed == list("LLLLLR")
    assert exchange(P.encode_move(9, "L", 5)) == []  # running: acknowledged when it ends
    assert exchange(P.encode_move(9, "L", 5)) == []  # a retry of the running move: no answer now
    assert exchange(advance_s=0.08) == [P.Ack(9, "DONE", 5, 0, "L", 5)]
    assert sim.executed.count("L") == 10


def test_supersede_stop_and_rejects(framed):
    sim, _, exchange = framed
    assert exchange(P.encode_move(1, "L", 10), advance_s=0.02) == []
    assert exchange(P.encode_move(2, "R", 10)) == [P.Ack(1, "SUPER", 2, 0, "L", 10)]
    assert exchange(P.encode_stop(3)) == [P.Ack(2, "STOP", 1, 0, "R", 10), P.Ack(3, "DONE", 0, 0, "S", 0)]
    assert exchange(P.frame("C,4,X,1"), P.frame("C,5,I,0"), P.frame("C,6,I")) == [
        P.Ack(4, "REJ_MOVE", 0, 0, "-", 0), P.Ack(5, "REJ_STEPS", 0, 0, "I", 0), P.Ack(6, "REJ_FORMAT", 0, 0, "-", 0),
    ]  # fmt: skip
    assert sim.executed == ["L", "L", "R"]


def test_a_clamped_move_says_which_limit(framed):
    sim, _, exchange = framed
    # at the start pose the bottom servo is at its maximum: tilt up clamps it (bit 0x008)
    (ack,) = exchange(P.encode_move(1, "U"))
    assert ack.status == "CLAMP" and ack.limits & kin.BOTTOM_MAX


def test_bad_frames_are_counted_and_never_move(framed):
    sim, clock, exchange = framed
    good = P.encode_move(1, "L")
    assert exchange(good[:-6] + b"0000\n", b"$C,2,L,1*abcd\n", b"$C,3,\rL,1*0000\n") == []
    clock.advance(0.02)
    (telemetry,) = [m for m in P.FramedParser().feed(sim.poll()) if isinstance(m, P.Telemetry)]
    assert telemetry.bad_frames == 3 and sim.executed == []


def test_pedals_win(framed):
    sim, _, exchange = framed
    exchange(P.encode_move(1, "L", 50), advance_s=0.02)
    sim.press_pedals(0x20)  # pan right
    assert exchange() == [P.Ack(1, "PEDAL", 2, 0, "L", 50)]
    assert exchange(P.encode_move(2, "L")) == [P.Ack(2, "REJ_PEDAL", 0, 0, "L", 1)]
    exchange(advance_s=0.17)  # a pedal step every 80 ms, from the press on
    assert sim.executed == ["L", "L", "R", "R", "R"]


def test_legacy_personality_quirks():
    clock = ManualClock()
    sim = ArmSimulator("legacy", clock, reboot_delay_s=0.1)
    clock.advance(0.1 + 0.14)
    parser = LegacyParser()
    banner, first = parser.feed(sim.poll())
    assert banner == LegacyBanner()
    # the state starts at z = 0 although the actuator sits at 40
    planar = kin.forward(0.0, 0.17, 2.97)
    assert first == LegacyTelemetry(140, 1.57, tuple(round(float(v), 2) for v in planar.camera_in),
                                    tuple(round(float(v), 2) for v in planar.sight))  # fmt: skip
    sim.receive(b"IIx")  # one queued byte per loop; non-command bytes ignored
    clock.advance(0.14)
    sim.poll()
    assert sim.executed == ["I"]
    clock.advance(0.28)
    sim.poll()
    assert sim.executed == ["I", "I"] and sim.joints.actuator_pos == int(sim.joints.actuator_pos)


def test_faults_are_seeded_and_a_stall_silences_the_arm():
    assert Faults(flip=0.5, seed=3).apply(b"abcdef" * 10) == Faults(flip=0.5, seed=3).apply(b"abcdef" * 10)
    clock = ManualClock()
    sim = ArmSimulator("framed", clock, reboot_delay_s=0.0)
    clock.advance(0.1)
    assert sim.poll()
    sim.stall()
    clock.advance(1.0)
    assert sim.poll() == b""
    sim.stall(False)
    clock.advance(0.02)
    assert P.FramedParser().feed(sim.poll())


def test_unknown_personality_is_refused():
    with pytest.raises(ArmError, match="unknown arm protocol 'serial'; expected 'framed' or 'legacy'"):
        ArmSimulator("serial")
