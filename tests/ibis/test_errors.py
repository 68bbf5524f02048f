"""The remaining error paths a user can hit, each with its message."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import pytest

from ravencam.config.arm import ArmSettings
from ravencam.errors import (
    ArmConnectionError,
    ArmProtocolError,
    ArmStateError,
    ArmTimeoutError,
    ArmValueError,
    InputError,
    OutputError,
)
from ravencam.ibis.clock import ManualClock
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.sim import Faults
from ravencam.ibis.telemetry_log import TelemetryLog, read_log, read_log_counted

from .conftest import advance_until, settle
from .test_cli import invoke


def test_an_unknown_url_scheme_names_the_port():
    with pytest.raises(
        ArmConnectionError, match=r"cannot open serial port 'foo://x': invalid URL, protocol 'foo'"
    ):
        ArmDriver("foo://x").open()


def test_an_unregistered_simulator_url_says_how_to_register_one():
    with pytest.raises(
        ArmConnectionError, match=r"no simulated arm is registered as 'ibissim://nobody'.*serve_url"
    ):
        ArmDriver("ibissim://nobody").open()


def test_driver_rejects_bad_moves_with_the_allowed_values(framed_arm):
    driver = framed_arm.connect()
    # Bad arguments are ValueErrors (ArmValueError); ArmProtocolError is for the wire only.
    with pytest.raises(
        ArmValueError, match=r"unknown arm command 'Q'; expected one of I O U D L R"
    ) as raised:
        driver.jog("Q")
    assert isinstance(raised.value, ValueError) and not isinstance(raised.value, ArmProtocolError)
    with pytest.raises(ArmValueError, match=r"steps = 0 is outside 1…100"):
        driver.jog("I", 0)


def test_a_command_the_firmware_rejects_raises_with_its_status(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.press_pedals(0x01)  # pressed after the last telemetry: only the firmware knows
    with pytest.raises(ArmStateError, match=r"pan left ×1 rejected by the arm: REJ_PEDAL"):
        driver.jog("L")
    assert "L" not in framed_arm.sim.executed


def test_waits_time_out_on_the_drivers_clock(framed_arm):
    driver = framed_arm.connect()
    framed_arm.sim.stall()
    with ThreadPoolExecutor(1) as pool:
        future = pool.submit(
            lambda: driver.wait_for_state(newer_than_s=framed_arm.clock.now(), timeout_s=0.5)
        )
        advance_until(framed_arm, future.done, what="the wait to end")
        with pytest.raises(ArmTimeoutError, match=r"no arm state from .* within 0.5 s"):
            future.result()


def test_too_many_unconfirmed_legacy_moves_are_refused(legacy_arm):
    driver = legacy_arm.connect()
    legacy_arm.sim.inbound = Faults(drop=1.0)  # the arm hears nothing, its telemetry goes on
    for _ in range(8):
        driver.jog("R")
        legacy_arm.clock.advance(0.051)  # the rate limit; fewer than 4 blocks pass in all
        settle(legacy_arm.server, driver)
    with pytest.raises(ArmStateError, match=r"pan right ×1 refused: 8 earlier moves not yet confirmed"):
        driver.jog("R")


def test_telemetry_log_errors_name_the_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    # Writing goes through ravencam.outputs: one OutputError sentence naming the file.
    with pytest.raises(OutputError, match=r"cannot write the telemetry log '.*file/arm.jsonl'"):
        TelemetryLog(blocker / "arm.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"t_s": 1, "kind": "x"}\nnot json\n{"t_s": 2}\n')
    # Issue 13: a damaged line no longer rejects the whole log; it is skipped and counted.
    assert read_log(bad) == [{"t_s": 1, "kind": "x"}, {"t_s": 2}]
    assert read_log_counted(bad).torn_lines == [2]
    with pytest.raises(InputError, match=r"cannot read the telemetry log"):
        read_log(tmp_path / "missing.jsonl")


def test_settings_ranges_name_the_field():
    with pytest.raises(ValueError, match="reconnect_min_s = 3.0 must not exceed reconnect_max_s = 2.0"):
        ArmSettings(reconnect_min_s=3.0)
    with pytest.raises(ValueError, match="legacy_tolerance_in"):
        ArmSettings(legacy_tolerance_in=0.05)


def test_the_manual_clock_never_runs_backwards():
    with pytest.raises(ValueError, match=r"duration_s = -1 must be ≥ 0"):
        ManualClock().advance(-1)


def test_arm_sim_cannot_create_its_port_under_a_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = invoke("sim", "--link", str(blocker / "tty"), "--duration", "0")
    assert result.exit_code == 2
    assert f"cannot create the simulated port at '{blocker / 'tty'}'" in result.output
