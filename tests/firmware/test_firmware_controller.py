"""The firmware's protocol state machine (host build), driven with an exact millisecond clock."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass

from ibis_wire import Ack, Telemetry, encode, split_frames


@dataclass
class Run:
    out: list[tuple[int, str]]  # (ms, body) of every frame sent
    states: list[str]

    def acks(self) -> list[tuple[int, Ack]]:
        return [(t, Ack.parse(b)) for t, b in self.out if b.startswith("A,")]

    def telemetry(self) -> list[tuple[int, Telemetry]]:
        return [(t, Telemetry.parse(b)) for t, b in self.out if b.startswith("T,")]


def run(host_tool: str, *script: str, session: bool = True) -> Run:
    """Script lines as ibis_host's controller command takes them; `send <body>` frames a body.

    With ``session``, a host session (``N,1``) is opened right before the first command (C or S), at
    the same millisecond, as the driver does after opening the port.
    """
    script = list(script)
    if session:
        first = next((i for i, line in enumerate(script) if line.startswith(("send C", "send S"))), None)
        if first is not None:
            script.insert(first, "send N,1")
    lines = []
    for line in script:
        if line.startswith("send "):
            line = "rx " + encode(line[5:]).decode().replace("\n", "\\n")
        lines.append(line)
    result = subprocess.run(
        [host_tool, "controller"], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True
    )
    out, states = [], []
    for line in result.stdout.splitlines():
        t, kind, rest = line.split(" ", 2)
        if kind == "OUT":
            bodies, bad = split_frames((rest + "\n").encode())
            assert bad == 0 and len(bodies) == 1, line
            out.append((int(t), bodies[0]))
        else:
            states.append(f"{t} {rest}")
    return Run(out, states)


def test_boot_frame_then_telemetry_every_20_ms(host_tool):
    r = run(host_tool, "at 200")
    assert r.out[0] == (0, "B,2,ravencam-ibis/0.2.0,01,-")
    telemetry = r.telemetry()
    assert [tm.frame for _, tm in telemetry] == list(range(11))
    assert [tm.ms for _, tm in telemetry] == [1] + [20 * k for k in range(1, 11)]
    assert telemetry[0][1].seq is None and telemetry[0][1].limits == 0x058


def test_a_move_steps_every_20_ms_and_is_acknowledged_when_it_ends(host_tool):
    r = run(host_tool, "at 10", "send C,1,L,4", "at 200")
    assert r.acks() == [(70, Ack(1, "DONE", 4, 0))]
    bases = {tm.ms: tm.base_rad for _, tm in r.telemetry()}
    assert bases[0 + 1] == 1.57 and bases[20] == 1.59 and bases[40] == 1.61 and bases[60] == 1.63
    assert bases[80] == 1.65


def test_a_retry_is_acknowledged_again_but_never_executed(host_tool):
    r = run(host_tool, "at 5", "send C,7,R,1", "at 30", "send C,7,R,1", "send C,7,R,1", "at 60", "state")
    assert [a for _, a in r.acks()] == [Ack(7, "DONE", 1, 0)] * 3
    assert r.states[-1].split()[1] == "155"  # one step: base 1.57 -> 1.55


def test_a_retry_of_a_running_move_is_not_answered_until_it_ends(host_tool):
    r = run(host_tool, "at 5", "send C,3,L,3", "at 15", "send C,3,L,3", "at 100", "state")
    assert r.acks() == [(45, Ack(3, "DONE", 3, 0))]
    assert r.states[-1].split()[1] == "163"


def test_retries_of_earlier_commands_are_recognised_after_newer_ones(host_tool):
    r = run(
        host_tool,
        "at 5",
        "send C,1,L,5",  # superseded by 2
        "at 30",
        "send C,2,L,1",
        "send C,3,Q,1",  # rejected
        "send C,1,L,5",  # a late retry of 1: answered SUPER again, not run
        "send C,2,L,1",
        "at 100",
        "state",
    )
    assert [a for _, a in r.acks()] == [
        Ack(1, "SUPER", 2, 0),
        Ack(2, "DONE", 1, 0),
        Ack(3, "REJ_MOVE", 0, 0),
        Ack(1, "SUPER", 2, 0),
        Ack(2, "DONE", 1, 0),
    ]
    assert r.states[-1].split()[1] == "163"  # 2 + 1 steps of 0.02 rad


def test_rejects_name_their_reason_and_do_not_move(host_tool):
    r = run(
        host_tool,
        "at 5",
        "send C,1,X,1",
        "send C,2,L,0",
        "send C,3,L,101",
        "send C,4,L",
        "send C,5,LL,1",
        "send S,6,1",
        "at 10",
        "state",
    )
    assert [a.status for _, a in r.acks()] == [
        "REJ_MOVE",
        "REJ_STEPS",
        "REJ_STEPS",
        "REJ_FORMAT",
        "REJ_MOVE",
        "REJ_FORMAT",
    ]
    assert r.states[-1].split()[1:5] == ["157", "297", "0.170000", "40"]


def test_bad_frames_are_dropped_counted_and_never_move(host_tool):
    r = run(
        host_tool, "at 5", "rx $C,1,L,1*0000\\n", "rx $Q*1234\\n", "send Q", "send C,x,L,1", "at 30", "state"
    )
    assert r.acks() == []
    assert r.states[-1].endswith("left 0 bad 4") and r.states[-1].split()[1] == "157"


def test_heartbeat_loss_drops_the_move_200_ms_after_the_last_host_frame(host_tool):
    r = run(host_tool, "at 10", "send C,1,L,100", "at 100", "send H", "at 1000")
    ((t, ack),) = r.acks()
    assert ack == Ack(1, "HOLD", 15, 0) and t == 300
    # Steps at 10, 30, ..., 290 (15 of them), none at or after 300 = 100 + 200.
    moving = [tm.ms for _, tm in r.telemetry() if tm.left > 0]
    assert max(moving) < 300


def test_a_newer_move_supersedes_and_stop_drops_pending_steps(host_tool):
    r = run(host_tool, "at 10", "send C,1,L,10", "at 50", "send C,2,R,10", "at 90", "send S,3", "at 200")
    assert [(t, a) for t, a in r.acks()] == [
        (50, Ack(1, "SUPER", 3, 0)),
        (90, Ack(2, "STOP", 3, 0)),
        (90, Ack(3, "DONE", 0, 0)),
    ]


def test_clamp_is_acknowledged_with_the_limit_bit(host_tool):
    beats = [line for t in range(100, 1600, 100) for line in (f"at {t}", "send H")]
    r = run(host_tool, "at 5", "send C,1,L,75", *beats, "at 1600")
    ((_, ack),) = r.acks()
    assert ack == Ack(1, "CLAMP", 75, 0x002)
    assert r.telemetry()[-1][1].limits & 0x002


def test_pedals_win_over_serial_moves(host_tool):
    r = run(
        host_tool,
        "at 5",
        "send C,1,R,50",
        "at 45",
        "pedals 10",  # pan left pedal
        "at 46",
        "send C,2,R,1",
        "at 206",
        "pedals 0",
        "at 220",
        "state",
    )
    assert [a for _, a in r.acks()] == [Ack(1, "PEDAL", 3, 0), Ack(2, "REJ_PEDAL", 0, 0)]
    # Three serial steps right, then pedal steps left at 46, 126, 206 ms (every 80 ms).
    assert r.states[-1].split()[1] == str(157 - 3 * 2 + 3 * 2)
    pedal_frames = [tm for _, tm in r.telemetry() if tm.pedals]
    assert pedal_frames and all(tm.pedals == 0x10 for tm in pedal_frames)


def test_a_full_output_queue_skips_telemetry_but_keeps_acknowledgements(host_tool):
    r = run(host_tool, "space 100", "at 100", "send C,1,L,1", "at 140")
    assert r.telemetry() == [] and r.acks()[0][1] == Ack(1, "DONE", 1, 0)
    r = run(host_tool, "at 50", "space 1024", "at 61")
    assert [tm.frame for _, tm in r.telemetry()][-1] == 3  # the counter kept counting periods


def test_version_request_answers_with_the_boot_frame(host_tool):
    r = run(host_tool, "at 5", "send V", "at 6")
    assert [b for _, b in r.out if b.startswith("B,")] == ["B,2,ravencam-ibis/0.2.0,01,-"] * 2


# --- host sessions (protocol version 2; issue 13: a move acknowledged DONE that never ran) ---------------
def test_a_second_host_session_runs_its_seq_1_instead_of_getting_the_first_hosts_ack(host_tool):
    """Two hosts one after the other, each starting at seq 1, the arm not reset in between: with
    version 1 the second host's pan got the first host's zoom acknowledgement and never ran."""
    r = run(
        host_tool,
        "at 5", "send N,1", "send C,1,I,5", "at 200", "state",   # host 1: zoom in ×5
        "send N,2", "send C,1,L,4", "at 400", "state",           # host 2: pan left ×4, also seq 1
        session=False,
    )  # fmt: skip
    acks = [a for _, a in r.acks()]
    assert acks == [Ack(1, "DONE", 5, 0), Ack(1, "DONE", 4, 0)]
    assert [(a.command, a.requested) for a in acks] == [("I", 5), ("L", 4)]
    before, after = r.states[0].split(), r.states[1].split()
    assert before[1] == "157" and after[1] == "165"  # the base moved 4 × 0.02 rad
    assert after[2] == before[2]  # and the zoom ran once (bottom unchanged by the pan)
    boots = [b for _, b in r.out if b.startswith("B,")]
    assert boots == [
        "B,2,ravencam-ibis/0.2.0,01,-",
        "B,2,ravencam-ibis/0.2.0,01,1",
        "B,2,ravencam-ibis/0.2.0,01,2",
    ]


def test_within_a_session_a_retry_is_still_answered_not_run(host_tool):
    r = run(
        host_tool,
        "at 5",
        "send N,9",
        "send C,1,R,1",
        "at 30",
        "send C,1,R,1",
        "at 60",
        "state",
        session=False,
    )
    assert [a for _, a in r.acks()] == [Ack(1, "DONE", 1, 0)] * 2
    assert r.states[-1].split()[1] == "155"


def test_no_command_runs_before_a_session(host_tool):
    r = run(host_tool, "at 5", "send C,1,L,3", "send S,2", "at 100", "state", session=False)
    acks = [a for _, a in r.acks()]
    assert [(a.status, a.command, a.requested) for a in acks] == [
        ("REJ_SESSION", "L", 3),
        ("REJ_SESSION", "S", 0),
    ]
    assert r.states[-1].split()[1] == "157"
    assert all(tm.seq is None for _, tm in r.telemetry())


def test_acknowledgements_name_the_command_and_steps_they_acknowledge(host_tool):
    r = run(host_tool, "at 5", "send C,1,U,2", "at 40", "send C,2,X,1", "send C,3,I,0", "send S,4", "at 60")
    named = [(a.seq, a.command, a.requested, a.status) for _, a in r.acks()]
    assert named == [
        (1, "U", 2, "CLAMP"),
        (2, "-", 0, "REJ_MOVE"),
        (3, "I", 0, "REJ_STEPS"),
        (4, "S", 0, "DONE"),
    ]


def test_a_new_session_stops_the_last_hosts_running_move_and_clears_seq(host_tool):
    r = run(host_tool, "at 5", "send C,1,L,50", "at 45", "send N,2", "at 100", "state")
    assert [(t, a) for t, a in r.acks()] == [(45, Ack(1, "STOP", 3, 0))]
    assert r.states[-1].split()[1] == "163"
    assert r.telemetry()[-1][1].seq is None and r.telemetry()[-1][1].left == 0


def test_unreadable_session_frames_are_dropped_and_counted(host_tool):
    r = run(host_tool, "at 5", "send N,0", "send N,65536", "send N", "send N,1,2", "send N,x", "at 10", "state",
            session=False)  # fmt: skip
    assert [b for _, b in r.out if b.startswith("B,")] == ["B,2,ravencam-ibis/0.2.0,01,-"]
    assert r.states[-1].endswith("bad 5")
