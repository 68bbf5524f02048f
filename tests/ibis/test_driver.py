"""The driver against the simulator over real ptys, every time on the injected manual clock."""

from __future__ import annotations

import concurrent.futures as futures
import math

import pytest
import serial

from ravencam.errors import ArmProtocolError, ArmStateError, ArmTimeoutError
from ravencam.ibis import protocol as P
from ravencam.ibis.sim import Faults
from ravencam.ibis.telemetry_log import TelemetryLog, read_log

from .conftest import advance_until, settle, wait_io

pool: futures.ThreadPoolExecutor  # a fresh one per test: the suite's guard fails a test that leaves threads


@pytest.fixture(autouse=True)
def _pool():
    global pool
    pool = futures.ThreadPoolExecutor(max_workers=2, thread_name_prefix="test-driver")
    yield pool
    pool.shutdown(wait=True, cancel_futures=True)


def run_while_advancing(arm, call, step_s=0.01, limit_s=5.0):
    """Run ``call`` in a worker while the manual clock advances; its result (or its exception)."""
    future = pool.submit(call)
    advance_until(arm, future.done, step_s=step_s, limit_s=limit_s, what="the call to finish")
    return future.result()


# --- framed ----------------------------------------------------------------------------------------------
def test_framed_state_pose_and_single_step_ack(framed_arm):
    driver = framed_arm.connect()
    state = driver.state
    assert state.joints.bottom_rad == 2.97 and state.limits == 0x058
    assert state.pose.position_mm == pytest.approx([65.1, 65.1, 0.1])
    ack = driver.jog("I")
    assert ack == P.Ack(1, "DONE", 1, 0, "I", 1)
    assert framed_arm.sim.executed == ["I"]
    state = framed_arm.fresh_state()
    assert state.joints.bottom_rad == pytest.approx(2.95) and state.message.last_seq == 1


def test_framed_long_move_runs_on_heartbeats_past_the_hold_time(framed_arm):
    driver = framed_arm.connect()
    ack = run_while_advancing(framed_arm, lambda: driver.jog("L", 20))  # 380 ms > 200 ms hold
    assert ack.status == "DONE" and ack.steps_done == 20
    assert framed_arm.sim.joints.base_rad == pytest.approx(1.97)


def test_framed_firmware_holds_when_the_host_falls_silent(framed_arm):
    framed_arm.connect()
    framed_arm.driver.close()  # nobody heartbeats now
    port = serial.Serial(framed_arm.server.path, 115200, timeout=0)
    try:
        parser = P.FramedParser()
        port.write(P.encode_move(9, "L", 50))
        acks: list = []
        start = framed_arm.clock.now()
        while not acks:
            framed_arm.clock.advance(0.01)
            rounds = framed_arm.server.rounds
            wait_io(lambda r=rounds: framed_arm.server.rounds >= r + 2, what="a pass of the pty server")
            acks += [m for m in parser.feed(port.read(65536)) if isinstance(m, P.Ack)]
            assert framed_arm.clock.now() - start < 1.0, "no HOLD acknowledgement"
        assert acks[0].status == "HOLD"
        # steps at 0, 20, …, 180 ms; none 200 ms or more after the last host frame
        assert acks[0].steps_done == 10
    finally:
        port.close()


def test_framed_lost_ack_is_retried_with_the_same_sequence_number_and_never_moves_twice(framed_arm):
    driver = framed_arm.connect()
    sim = framed_arm.sim
    sim.faults.drop = 1.0  # the arm's output is lost: the first ack never arrives
    future = pool.submit(lambda: driver.jog("R"))
    wait_io(lambda: sim.executed, what="the move to execute")
    settle(framed_arm.server, driver)
    sim.faults.drop = 0.0
    advance_until(framed_arm, future.done, what="the retry")
    assert future.result() == P.Ack(1, "DONE", 1, 0, "R", 1)
    assert sim.executed == ["R"]
    assert driver.link_counters()["retries"] == 1


def test_framed_no_ack_after_all_retries_is_a_timeout_naming_the_tries(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.stall()
    with pytest.raises(
        ArmTimeoutError, match=r"no acknowledgement of R×1 \(seq 1\) .* after 3 tries of 0.2 s"
    ):
        run_while_advancing(framed_arm, lambda: driver.jog("R"))
    assert framed_arm.sim.executed == []


def test_stalled_arm_goes_stale_and_no_command_is_sent(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.stall()
    framed_arm.clock.advance(0.6)
    with pytest.raises(
        ArmStateError, match=r"pan left ×1 refused: the arm's state is 0\.6\d s old \(limit 0\.5 s\)"
    ):
        driver.jog("L")
    assert framed_arm.sim.executed == [] and driver.link_counters()["refused"] == 1
    framed_arm.sim.stall(False)
    framed_arm.fresh_state()
    assert driver.jog("L").status == "DONE"


def test_moves_that_would_clamp_are_refused_with_the_limit(framed_arm):
    driver = framed_arm.connect()
    # At the start pose the bottom servo sits at its maximum: tilt up would clamp it.
    with pytest.raises(ArmStateError, match=r"tilt up ×1 refused: it would clamp at bottom_max"):
        driver.jog("U")
    with pytest.raises(ArmStateError, match=r"pan left ×71 refused: it would clamp at base_max"):
        driver.jog("L", 71)
    assert framed_arm.sim.executed == []


def test_at_limit_names_the_moves_that_would_clamp_and_the_loop_sends_the_rest(framed_arm):
    from ravencam.control.policy import PolicyDecision
    from ravencam.pipeline.loop import _within_limits

    driver = framed_arm.connect()
    blocked = driver.at_limit("UDLRU")  # the start pose: bottom servo at its maximum, top at its minimum
    assert list(blocked) == ["U", "D"] and blocked["U"].startswith(
        "it would clamp at bottom_max (limits: servos"
    )
    with pytest.raises(ValueError, match="X"):
        driver.at_limit("X")
    # a proposal whose tilt is at its limit: the pan still goes, and the sentence says what did not
    send, why = _within_limits(driver, PolicyDecision(tilt="up", pan="left", reason="r"))
    assert send.commands == "L" and send.reason == "r"
    assert why.startswith("tilt up ×1 not sent: it would clamp at bottom_max")
    driver.send(send)
    assert framed_arm.sim.executed == ["L"]
    unchanged = PolicyDecision(pan="right")
    assert _within_limits(driver, unchanged) == (unchanged, "")


def test_the_policy_is_told_the_arm_s_limits_before_it_decides(framed_arm):
    from ravencam.pipeline.loop import _arm_limits

    driver = framed_arm.connect()
    limits = _arm_limits(driver, 2)  # the boot pose: tilt both ways and zoom out at their limits
    assert sorted(limits) == ["D", "O", "U"]
    assert limits["U"].steps == 0 and limits["U"].why.startswith("it would clamp at bottom_max")
    assert limits["O"].steps == 0 and "actuator_min" in limits["O"].why
    assert _arm_limits(None, 2) == {} and _arm_limits(object(), 2) == {}  # no arm, or one that cannot say


def test_a_zoom_of_two_steps_counts_both_against_the_limit_and_the_loop_sends_the_one_that_fits(framed_arm):
    from ravencam.control.policy import PolicyDecision
    from ravencam.pipeline.loop import _arm_limits, _within_limits

    driver = framed_arm.connect()
    for _ in range(2):  # two steps in from the boot pose, where the actuator sits at its limit
        driver.jog("I")  # +3 on the actuator; a zoom out step is -4
        for _ in range(3):
            framed_arm.fresh_state()
    assert driver.at_limit("O") == {} and list(driver.at_limit("OO")) == ["O"]
    assert _arm_limits(driver, 2)["O"].steps == 1  # of the policy's two steps, one still goes
    send, why = _within_limits(driver, PolicyDecision(zoom="out", pan="left", zoom_steps=2, reason="r"))
    assert send.commands == "OL" and why.startswith("zoom out ×2 not sent: it would clamp at")
    assert why.endswith("; zoom out ×1 sent")
    driver.send(send)
    assert framed_arm.sim.executed == ["I", "I", "O", "L"]


def test_rate_limit_refuses_a_second_command_too_soon(framed_arm):
    driver = framed_arm.connect()
    driver.jog("L")
    with pytest.raises(ArmStateError, match=r"below the rate limit's 50 ms \(20 commands/s\)"):
        driver.jog("R")
    framed_arm.fresh_state()
    framed_arm.fresh_state()
    framed_arm.fresh_state()
    assert driver.jog("R").status == "DONE"


def test_no_command_before_the_first_state(framed_arm):
    framed_arm.driver.open(wait=False)
    with pytest.raises(ArmStateError, match=r"the arm's state is unknown \(no telemetry yet\)"):
        framed_arm.driver.jog("I")


def test_pedals_win_and_the_driver_refuses_meanwhile(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.press_pedals(0x10)  # pan left
    advance_until(framed_arm, lambda: driver.state.pedals == 0x10, what="pedal telemetry")
    with pytest.raises(ArmStateError, match="a foot pedal is pressed"):
        driver.jog("R")


def test_close_during_a_move_stops_it_and_the_arm_holds(framed_arm):
    driver = framed_arm.connect()
    future = pool.submit(lambda: driver.jog("L", 40))
    advance_until(framed_arm, lambda: len(framed_arm.sim.executed) >= 5, what="the move to start")
    driver.close()
    # The stop frame ends the move at once (acked STOP); the arm takes no further step.
    done = len(framed_arm.sim.executed)
    framed_arm.clock.advance(0.2)
    settle(framed_arm.server, driver)
    assert len(framed_arm.sim.executed) == done < 40
    with pytest.raises(ArmStateError):
        future.result(timeout=5)


def test_unplug_is_detected_at_once_and_20_of_20_replugs_reconnect(framed_arm):
    driver = framed_arm.connect()
    detections_s = []
    for cycle in range(20):
        framed_arm.server.unplug()
        unplugged_s = framed_arm.clock.now()
        # The clock stands still: detection needs the failing read, not time.
        wait_io(lambda: not driver.link_up, what="link down")
        detections_s.append(driver.link_down_since_s - unplugged_s)
        with pytest.raises(ArmStateError, match="the link to .* is down"):
            driver.jog("L")
        framed_arm.server.replug()
        advance_until(framed_arm, lambda: driver.link_up, what="reconnect")
        # Reconnected but the arm is still booting: no move before fresh state.
        if driver.state is None:
            with pytest.raises(ArmStateError, match="state is unknown"):
                driver.jog("L")
        advance_until(framed_arm, lambda: driver.state is not None, what="fresh state")
        framed_arm.fresh_state()
        framed_arm.fresh_state()
        framed_arm.fresh_state()
        assert driver.jog("L" if cycle % 2 else "R").status == "DONE"
    counters = driver.link_counters()
    assert counters["reconnects"] == 20 and counters["link_downs"] == 20
    assert max(detections_s) <= 0.5


def test_bit_errors_on_the_line_are_counted_and_never_become_state(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.faults.flip = 0.002
    accepted = set()
    for _ in range(100):
        framed_arm.clock.advance(0.02)
        settle(framed_arm.server, driver)
        m = driver.state.message
        accepted.add(m.frame)
        # The arm does not move: every accepted frame carries the start pose, digit for digit.
        assert (m.base_rad, m.bottom_rad, m.top_rad, m.actuator_pos) == (1.57, 2.97, 0.17, 40)
        assert (m.camera_mm, m.sight, m.limits) == ((65.1, 65.1, 0.1), (0.9943, -0.1064, 0.0008), 0x058)
    counters = driver.link_counters()
    assert counters["crc_errors"] > 0 and len(accepted) > 50


def test_firmware_clock_offset_maps_arm_times_to_host_times(framed_arm):
    driver = framed_arm.connect()
    for _ in range(5):
        state = framed_arm.fresh_state()
    host = driver.host_time_of(state.firmware_ms)
    assert host == pytest.approx(state.t_s, abs=0.021)
    assert driver.state_at(state.t_s + 1e-3) is not None
    assert driver.state_at(state.t_s - 100.0) is None


def test_dry_run_sends_nothing_and_logs_what_it_would(tmp_path, framed_arm):
    log = TelemetryLog(tmp_path / "arm.jsonl")
    framed_arm.driver = type(framed_arm.driver)(
        framed_arm.server.path, framed_arm.settings, clock=framed_arm.clock, log=log, dry_run=True
    )
    driver = framed_arm.connect()
    assert driver.jog("I") is None
    settle(framed_arm.server, driver)
    assert framed_arm.sim.executed == []
    records = read_log(tmp_path / "arm.jsonl")
    assert list(records[0])[0] == "t_s"
    commands = [r for r in records if r["kind"] == "command"]
    assert commands == [{"t_s": commands[0]["t_s"], "kind": "command", "sent": "$C,1,I,1*F24D",
                         "what": "I×1", "dry_run": True}]  # fmt: skip
    assert any(r["kind"] == "telemetry" for r in records)


# --- legacy ----------------------------------------------------------------------------------------------
def test_legacy_dead_reckoning_follows_the_arm(legacy_arm):
    driver = legacy_arm.connect()
    assert driver.state.joints == legacy_arm.sim.joints  # homed at the banner
    for move in "IIIIDL":
        assert driver.jog(move) is None
        advance_until(legacy_arm, lambda: driver.state.steps_left == 0, step_s=0.07, what="confirmation")
        # the original prints the block before it moves: one more loop shows the new state
        legacy_arm.fresh_state()
        legacy_arm.fresh_state()
    assert driver.state.joints == legacy_arm.sim.joints
    assert legacy_arm.sim.executed == list("IIIIDL")


def test_legacy_pedal_motion_makes_the_estimate_disagree_and_stops_moves(legacy_arm):
    warnings = []
    legacy_arm.driver.on_warning = warnings.append
    driver = legacy_arm.connect()
    legacy_arm.sim.press_pedals(0x04)  # zoom in, behind the driver's back
    advance_until(legacy_arm, lambda: warnings, step_s=0.07, what="a dead-reckoning warning")
    legacy_arm.sim.press_pedals(0)
    assert "dead reckoning disagrees with telemetry" in warnings[0]
    with pytest.raises(ArmStateError, match="the arm moved on its own .pedals.. or lost a command"):
        driver.jog("O")


def test_legacy_reboot_mid_block_rehomes_the_estimate(legacy_arm):
    driver = legacy_arm.connect()
    driver.jog("I")
    advance_until(legacy_arm, lambda: legacy_arm.sim.executed, step_s=0.07, what="the move")
    legacy_arm.sim.reboot(mid_block=True)
    advance_until(legacy_arm, lambda: driver.link_counters()["incomplete_blocks"] >= 1, step_s=0.07,
                  what="the cut block")  # fmt: skip
    legacy_arm.fresh_state()
    advance_until(legacy_arm, lambda: driver.state.t_s >= legacy_arm.clock.now() - 0.01, step_s=0.07)
    assert driver.state.joints.bottom_rad == 2.97 and driver.state.joints.z_in == 0.0
    legacy_arm.fresh_state()
    assert driver.jog("L") is None


def _late_driver(arm, settings=None):
    """A second driver opening the same running arm: telemetry, but no banner (no DTR reset here)."""
    from ravencam.ibis.driver import ArmDriver

    arm.driver.close()
    late = ArmDriver(arm.server.path, settings or arm.settings, clock=arm.clock)
    arm.driver = late
    late.open(wait=False)
    advance_until(arm, lambda: late.state is not None, step_s=0.07, what="telemetry")
    return late


def test_legacy_arm_that_booted_long_before_has_its_joints_recovered_and_moves(legacy_arm):
    """Issue 15: a legacy arm that did not just reset could not be moved ("no boot banner seen"). The
    joints come back from the telemetry with the original's inverse kinematics, and moves follow."""
    driver = legacy_arm.connect()
    for move, steps in (("I", 6), ("U", 3), ("L", 4)):
        driver.jog(move, steps)
        advance_until(legacy_arm, lambda: driver.state.steps_left == 0, step_s=0.07, what="the moves")
        legacy_arm.clock.advance(0.2)
    late = _late_driver(legacy_arm)
    truth = legacy_arm.sim.joints
    got = late.state.joints
    assert (got.base_rad, got.bottom_rad, got.actuator_pos) == pytest.approx(
        (truth.base_rad, truth.bottom_rad, truth.actuator_pos), abs=1e-9
    )
    assert got.top_rad == pytest.approx(truth.top_rad, abs=0.005) and not math.isnan(
        late.state.pose.position_mm[0]
    )
    assert late.link_counters()["legacy_recoveries"] == 1
    executed = len(legacy_arm.sim.executed)
    for move in "IIOUDLR":
        late.jog(move)
        advance_until(legacy_arm, lambda: late.state.steps_left == 0, step_s=0.07, what="the move")
        legacy_arm.clock.advance(0.2)
    assert legacy_arm.sim.executed[executed:] == list("IIOUDLR")
    assert late.link_counters()["legacy_mismatches"] == 0
    end = late.state.joints
    assert (end.bottom_rad, end.base_rad) == pytest.approx(
        (legacy_arm.sim.joints.bottom_rad, legacy_arm.sim.joints.base_rad), abs=1e-9
    )


def test_legacy_arm_at_its_boot_pose_is_recovered_with_the_z_quirk(legacy_arm):
    legacy_arm.connect()
    late = _late_driver(legacy_arm)
    # The original keeps z = 0 at boot while the actuator sits at 40: the recovery says the same.
    j = late.state.joints
    assert (j.z_in, j.actuator_pos, j.bottom_rad, j.base_rad) == (0.0, 40, 2.97, 1.57)
    assert j.top_rad == pytest.approx(0.17, abs=0.002)
    late.jog("I")
    advance_until(legacy_arm, lambda: late.state.steps_left == 0, step_s=0.07, what="the move")
    assert late.state.joints.actuator_pos == legacy_arm.sim.joints.actuator_pos


def test_legacy_telemetry_that_fits_no_joints_refuses_moves_naming_why(legacy_arm):
    legacy_arm.connect()
    other = legacy_arm.settings.model_copy(
        update={"geometry": legacy_arm.settings.geometry.model_copy(update={"lower_arm_in": 9.5})}
    )
    late = _late_driver(legacy_arm, other)
    assert late.state.joints is None
    with pytest.raises(ArmStateError, match=r"fits no joint state of the original firmware's kinematics"):
        late.jog("I")


# --- corrupted commands ----------------------------------------------------------------------------------
def test_framed_corrupted_commands_never_move_the_arm_wrongly_or_twice(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.inbound = Faults(flip=0.03, seed=7)  # about one frame in three is hit
    acked, timeouts = [], 0
    for i in range(40):
        letter = "L" if i % 2 else "R"
        try:
            run_while_advancing(framed_arm, lambda m=letter: driver.jog(m))
            acked.append(letter)
        except ArmTimeoutError:
            timeouts += 1
        framed_arm.clock.advance(0.06)
        framed_arm.fresh_state()
    # Exactly the acknowledged moves ran, each once, in order; the corrupted frames were counted.
    assert framed_arm.sim.executed == acked
    assert driver.link_counters()["retries"] > 0
    assert driver.state.message.bad_frames > 0
    assert len(acked) + timeouts == 40


def _seed_turning(letter: str, into: str) -> int:
    return next(s for s in range(1000) if Faults(flip=1.0, seed=s).apply(letter.encode()) == into.encode())


def test_legacy_d_flipped_into_l_is_caught_by_dead_reckoning(legacy_arm):
    warnings = []
    legacy_arm.driver.on_warning = warnings.append
    driver = legacy_arm.connect()
    for _ in range(4):  # away from the top servo's minimum, where tilt down is allowed
        driver.jog("I")
        advance_until(legacy_arm, lambda: driver.state.steps_left == 0, step_s=0.07, what="confirmation")
        legacy_arm.clock.advance(0.06)
    legacy_arm.sim.inbound = Faults(flip=1.0, seed=_seed_turning("D", "L"))  # 0x44 ^ 0x08 = 0x4C
    driver.jog("D")
    advance_until(legacy_arm, lambda: warnings, step_s=0.07, what="a dead-reckoning warning")
    assert legacy_arm.sim.executed == ["I", "I", "I", "I", "L"]  # the arm panned instead of tilting
    assert "dead reckoning disagrees with telemetry" in warnings[0]
    with pytest.raises(ArmStateError, match="dead reckoning"):
        driver.jog("O")


def test_legacy_lost_command_is_detected(legacy_arm):
    warnings = []
    legacy_arm.driver.on_warning = warnings.append
    driver = legacy_arm.connect()
    legacy_arm.sim.inbound = Faults(drop=1.0)
    driver.jog("I")
    advance_until(legacy_arm, lambda: warnings, step_s=0.07, what="a lost-command warning")
    assert "1 sent moves not carried out after 4 telemetry blocks" in warnings[0]
    assert legacy_arm.sim.executed == []


def test_framed_reboot_mid_frame_counts_the_cut_frame_and_resyncs(framed_arm):
    driver = framed_arm.connect()
    driver.jog("L")
    framed_arm.fresh_state()
    framed_arm.sim.reboot(mid_block=True)
    advance_until(framed_arm, lambda: driver.boot is not None and driver.state.joints.base_rad == 1.57,
                  what="the rebooted arm's telemetry")  # fmt: skip
    counters = driver.link_counters()
    assert counters["cut_frames"] + counters["format_errors"] >= 1
    assert driver.boot.reset_flags == 0x02
    framed_arm.clock.advance(0.06)
    framed_arm.fresh_state()
    assert driver.jog("L").seq == 2  # the rebooted firmware remembers no sequence number: it runs


def test_send_carries_out_a_control_proposal_one_step_per_letter(framed_arm):
    from ravencam.control import Proposal

    driver = framed_arm.connect()
    acks = driver.send(Proposal(zoom="in", tilt="none", pan="right"))
    assert [a.status for a in acks] == ["DONE", "DONE"]
    assert framed_arm.sim.executed == ["I", "R"]
    assert driver.send(Proposal()) == []  # no move, nothing sent


# --- host sessions and acknowledgements that name their command (issue 13, item 1) ------------------------
def test_a_new_driver_opens_a_new_session_and_its_seq_1_runs(framed_arm):
    """Two hosts one after the other on one arm that did not reset: the second's seq 1 is executed, not
    answered with the first's acknowledgement."""
    from ravencam.ibis.driver import ArmDriver

    first = framed_arm.connect()
    zoom = pool.submit(lambda: first.jog("I", 5))  # acknowledged when the five steps end
    advance_until(framed_arm, zoom.done, what="the zoom")
    assert zoom.result() == P.Ack(1, "DONE", 5, 0, "I", 5)
    first.close()
    second = ArmDriver(framed_arm.server.path, framed_arm.settings, clock=framed_arm.clock)
    framed_arm.driver = second
    second.open(wait=False)
    advance_until(framed_arm, lambda: second.ready, what="the second session")
    assert second.boot.session is not None and second.link_counters()["sessions"] == 1
    ack = second.jog("L", 1)
    assert ack == P.Ack(1, "DONE", 1, 0, "L", 1)
    assert framed_arm.sim.executed == list("IIIIIL")


def test_an_acknowledgement_of_another_command_is_refused_and_moves_stop(framed_arm):
    """A firmware that answers a sequence number with a remembered acknowledgement of another command
    (version 1 did, across hosts) cannot fake a move: the driver checks what the ack names."""
    driver = framed_arm.connect()
    framed_arm.sim._personality.ended[1] = P.format_ack(P.Ack(1, "DONE", 5, 0, "I", 5))
    with pytest.raises(ArmProtocolError, match=r"acknowledged seq 1 as I×5 \(DONE\), but L×4 was sent"):
        driver.jog("L", 4)
    assert driver.link_counters()["ack_mismatches"] == 1
    framed_arm.clock.advance(0.1)
    with pytest.raises(ArmStateError, match=r"refused: the arm acknowledged seq 1 as I×5"):
        driver.jog("R")
    assert framed_arm.sim.executed == []


def test_moves_wait_for_the_session_to_be_confirmed(framed_arm):
    framed_arm.sim.inbound.drop = 1.0  # the arm hears nothing: no N, no session
    driver = framed_arm.driver
    driver.open(wait=False)
    advance_until(framed_arm, lambda: driver.state is not None, what="telemetry")
    with pytest.raises(ArmStateError, match=r"refused: the arm has not confirmed this host's session yet"):
        driver.jog("L")


def test_a_version_1_firmware_is_named_and_refused(framed_arm):
    framed_arm.sim._personality.banner_frame = lambda: P.frame("B,1,ravencam-ibis/0.1.0,01")
    framed_arm.sim.reboot()
    driver = framed_arm.driver
    driver.open(wait=False)
    advance_until(framed_arm, lambda: driver.link.fatal and driver.state, what="the boot frame and telemetry")
    with pytest.raises(ArmStateError, match=r"firmware speaks protocol version 1 \(ravencam-ibis/0.1.0\); this "
                       r"ravencam needs version 2"):  # fmt: skip
        driver.jog("L")


# --- stop() from another thread (issue 15) -----------------------------------------------------------------
def test_stop_from_another_thread_ends_a_running_move_at_once(framed_arm):
    driver = framed_arm.connect()
    future = pool.submit(lambda: driver.jog("L", 50))
    advance_until(framed_arm, lambda: len(framed_arm.sim.executed) >= 5, what="the move to start")
    done = len(framed_arm.sim.executed)
    stopped = pool.submit(driver.stop)  # as a web view's STOP button would, from its own thread
    # No clock time passes: the stop frame takes effect before the next step is due (within 20 ms).
    wait_io(future.done, what="the move's acknowledgement")
    ack = future.result()
    assert ack.status == "STOP" and ack.steps_done == done
    assert stopped.result(timeout=5) == P.Ack(2, "DONE", 0, 0, "S", 0)
    framed_arm.clock.advance(0.2)
    settle(framed_arm.server, driver)
    assert len(framed_arm.sim.executed) == done


def test_stop_keeps_the_rest_of_a_proposal_from_being_sent(legacy_arm):
    driver = legacy_arm.connect()

    class Proposal:
        @property
        def commands(self):
            yield "I"
            driver.stop()  # pressed between two letters
            yield "I"

    with pytest.raises(ArmStateError, match=r"zoom in ×1 not sent: the arm was stopped"):
        driver.send(Proposal())
    advance_until(legacy_arm, lambda: legacy_arm.sim.executed, step_s=0.07, what="the first letter")
    assert legacy_arm.sim.executed == ["I"] and driver.link_counters()["stops"] == 1
