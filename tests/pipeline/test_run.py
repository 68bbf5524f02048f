"""The one loop, run_drive, over the sim source and the real driver: its observers and its controls."""

import threading

import numpy as np
import pytest
from support.cameras import SMALL

from ravencam.config import Settings
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.sim import ArmSimulator, close_url, serve_url
from ravencam.pipeline.controls import LoopControls
from ravencam.pipeline.drive import run_drive
from ravencam.pipeline.perceive import truth_perceiver
from ravencam.pipeline.session import open_drive_source
from ravencam.sources import StereoFrame


def settings_fast():
    policy = Settings().policy.model_copy(
        update={"min_dwell_s": 0.0, "smoothing_tau_s": 0.0, "lost_after_s": 0.0}
    )
    return Settings(camera=SMALL).model_copy(update={"policy": policy})


@pytest.fixture
def arm(request):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    for letter in "I" * 20:
        sim.move(letter)
    url = serve_url(sim, f"run-{request.node.name}")
    with ArmDriver(url, settings_fast().arm) as driver:
        driver.wait_for_state()
        yield sim, driver
    close_url(url)  # the suite's guard (tests/conftest.py) fails a test that leaves it registered


def _run(driver, steps=None, **kwargs):
    """run_drive on the displaced scenario's sim source, truth perception, the fast settings."""
    with open_drive_source("sim", settings_fast(), driver, scenario="displaced", steps=steps) as source:
        return run_drive(source, driver, settings_fast(), perceive=truth_perceiver, steps=steps, **kwargs)


class Recorder:
    def __init__(self, then=None):
        self.calls, self.then = [], then

    def on_start(self, info):
        self.calls.append(("start", info["source"], info["camera"]))

    def on_step(self, step, frame):
        assert isinstance(frame, StereoFrame) and frame.index == step.index and frame.truth is not None
        self.calls.append(("step", step.index, step.line))
        if self.then is not None:
            self.then(step)

    def on_end(self, summary):
        self.calls.append(("end", summary["metrics"]["steps"]))


def test_observers_see_start_every_step_and_end_in_order(arm):
    sim, driver = arm
    seen = Recorder()
    result = _run(driver, 4, autonomy="shadow", observers=[seen])
    assert seen.calls[0] == ("start", "sim", SMALL)
    assert [c[1] for c in seen.calls[1:-1]] == [0, 1, 2, 3]
    assert [c[2] for c in seen.calls[1:-1]] == result.records  # the observers saw the run log's lines
    assert seen.calls[-1] == ("end", 4)


def _from_another_thread(action):
    worker = threading.Thread(target=action)
    worker.start()
    worker.join()


def test_autonomy_set_from_another_thread_is_read_at_the_next_step(arm):
    sim, driver = arm
    controls = LoopControls("on")

    def switch(step):
        if step.index == 5:
            _from_another_thread(lambda: setattr(controls, "autonomy", "shadow"))

    result = _run(driver, 14, controls=controls, observers=[Recorder(switch)])
    autonomy = [r["autonomy"] for r in result.records]
    assert autonomy == ["on"] * 6 + ["shadow"] * 8
    assert "".join(r["sent"] for r in result.records[:6]), "the displaced start moves the arm while on"
    assert all(r["sent"] == "" for r in result.records[6:])
    assert sim.executed[20:] == list("".join(r["sent"] for r in result.records))


def test_stop_reaches_the_driver_at_once_and_the_loop_holds(arm):
    sim, driver = arm
    controls = LoopControls("on")
    counted = {}

    def stop(step):
        if step.index == 2:
            before = driver.link_counters()["bytes_out"]
            _from_another_thread(controls.request_stop)  # ArmDriver.stop waits for the arm's DONE
            counted["stop"] = driver.link_counters()["bytes_out"] - before

    result = _run(driver, 8, controls=controls, observers=[Recorder(stop)])
    assert counted["stop"] > 0 and controls.stop_errors == []  # the stop frame went out from that thread
    assert all(r["sent"] == "" and r["refused"] == "holding: STOP requested" for r in result.records[3:])
    controls.resume()
    assert controls.held is None


def test_end_requested_ends_the_run_after_the_step(arm):
    sim, driver = arm
    controls = LoopControls("shadow")
    result = _run(
        driver,
        controls=controls,
        observers=[Recorder(lambda step: step.index == 2 and controls.request_end())],
    )
    assert result.interrupted and len(result.records) == 3


def test_the_loop_times_every_stage_on_its_injected_clock(arm):
    sim, driver = arm
    ticks = iter(range(10**6))

    def clock():  # one tick per reading: every stage of the loop takes a whole number of ticks
        return float(next(ticks))

    result = _run(driver, 2, autonomy="shadow", clock=clock)
    for rec in result.records:
        assert set(rec["latency_ms"]) == {"capture", "perception", "geometry", "policy", "command"}
        assert all(v >= 1000.0 and v % 1000.0 == 0 for v in rec["latency_ms"].values())


def test_bad_autonomy_is_refused_by_the_controls():
    controls = LoopControls()
    with pytest.raises(ValueError, match="autonomy must be on, shadow or off, got 'maybe'"):
        controls.autonomy = "maybe"
    assert controls.autonomy == "shadow"


def test_the_sim_source_renders_from_the_simulated_arms_true_joints(arm):
    from ravencam.ibis import kinematics as kin

    sim, driver = arm
    with open_drive_source("sim", settings_fast(), driver, scenario="displaced", steps=2) as source:
        reported = driver.state.pose
        for letter in "RRRR":  # the arm moves; no telemetry has told the driver yet
            sim.move(letter)
        frame = source.read()
    true = kin.pose_of_joints(sim.joints)
    np.testing.assert_allclose(frame.truth.pose.position_mm, true.position_mm)
    np.testing.assert_allclose(frame.truth.pose.optical_axis, true.optical_axis)
    assert not np.allclose(frame.truth.pose.optical_axis, reported.optical_axis)
