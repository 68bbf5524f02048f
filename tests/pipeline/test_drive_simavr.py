"""The closed loop driving the real IBIS firmware running in simavr (a short run)."""

import pytest
from support.cameras import SMALL
from support.simavr import requirements_missing, run_firmware

from ravencam.config import Settings
from ravencam.ibis.driver import ArmDriver
from ravencam.pipeline.drive import run_drive
from ravencam.pipeline.perceive import truth_perceiver
from ravencam.pipeline.session import open_drive_source

pytestmark = pytest.mark.simavr


@pytest.fixture(autouse=True)
def _needs_simavr():
    missing = requirements_missing()
    if missing:
        pytest.skip(missing)


def test_drive_moves_the_firmware_and_every_move_is_acknowledged(tmp_path):
    settings = Settings(camera=SMALL)
    with (
        run_firmware(tmp_path / "ibis.pty") as firmware,
        ArmDriver(str(tmp_path / "ibis.pty"), settings.arm) as driver,
    ):
        driver.wait_for_state(timeout_s=5.0)  # the boot banner came; a move needs telemetry too
        ack = driver.jog("I", 20)  # off the boot pose's joint limits, as a surgeon would leave it
        assert ack is not None and ack.status == "DONE", ack
        state = driver.wait_for_state()
        for _ in range(500):  # the firmware steps the 20 moves out over time; wait on telemetry for the end
            if state.steps_left == 0 and state.joints.actuator_pos > 40:
                break
            state = driver.wait_for_state(newer_than_s=state.t_s, timeout_s=2.0)
        assert state.steps_left == 0
        with open_drive_source("sim", settings, driver, scenario="displaced", steps=25) as source:
            result = run_drive(source, driver, settings, perceive=truth_perceiver, autonomy="on", steps=25)
        counters = driver.link_counters()
    assert firmware.log() is not None
    assert result.metrics["commands"] > 0  # the displaced start makes the loop move
    assert counters["ack_timeouts"] == 0 and counters["crc_errors"] == 0
    assert counters["commands"] >= result.metrics["commands"]
