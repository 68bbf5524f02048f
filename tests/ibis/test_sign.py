"""Closed-loop sign test: commands move the image the way the geometry layer expects.

A simulated arm (both firmwares, through the ``ibissim://`` URL), the driver's reported pose and a
pinhole projection with the stereo camera's intrinsics: a point right of the image centre comes toward
it after ``pan right``, a point above it after ``tilt up``, and ``zoom in`` spreads points apart. This
pins the kinematics convention (``ravencam.ibis.kinematics``) to the camera basis of docs/design.md, "Camera basis".
"""

from __future__ import annotations

import numpy as np
import pytest

from ravencam.config import StereoCamera
from ravencam.config.arm import ArmSettings
from ravencam.ibis.clock import ManualClock
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.sim import ArmSimulator, close_url, serve_url

from .conftest import wait_io

CAMERA = StereoCamera()


def project(pose, points_arm: np.ndarray) -> np.ndarray:
    """``(N, 3)`` arm-frame mm → ``(N, 2)`` px, pinhole of the midpoint camera."""
    cam = pose.to_camera(points_arm)
    assert np.all(cam[:, 2] > 0), "the scene point is behind the camera"
    return np.stack([CAMERA.fx * cam[:, 0] / cam[:, 2] + CAMERA.cx,
                     CAMERA.fy * cam[:, 1] / cam[:, 2] + CAMERA.cy], axis=1)  # fmt: skip


class ClosedLoop:
    def __init__(self, protocol: str, name: str) -> None:
        self.clock = ManualClock()
        self.sim = ArmSimulator(protocol, self.clock, reboot_delay_s=0.0)
        self.url = serve_url(self.sim, name)
        self.driver = ArmDriver(self.url, ArmSettings(protocol=protocol), clock=self.clock)
        self.driver.open(wait=False)
        self.fresh()

    def fresh(self):
        # Legacy blocks come every 0.14 s and show the state before that loop's move: wait two.
        for _ in range(2 if self.driver.protocol == "legacy" else 1):
            now = self.clock.advance(self.sim.period_s)
            wait_io(lambda t=now: self.driver.state is not None and self.driver.state.t_s >= t,
                    what="fresh state")  # fmt: skip
        return self.driver.state

    def move(self, letter: str, times: int):
        for _ in range(times):
            self.driver.jog(letter)
            self.clock.advance(0.06)  # the command-rate limit
            self.fresh()
        return self.fresh().pose

    def close(self) -> None:
        self.driver.close()
        close_url(self.url)


@pytest.fixture(params=["framed", "legacy"])
def loop(request):
    arm = ClosedLoop(request.param, f"sign-{request.param}")
    # Away from the start pose's limits (the bottom servo starts at its maximum).
    arm.move("I", 6)
    arm.move("U", 2)
    yield arm
    arm.close()


def scene_point(pose, right_mm: float = 0.0, up_mm: float = 0.0, depth_mm: float = 150.0) -> np.ndarray:
    h, v, n = pose.basis
    return pose.position_mm + depth_mm * n + right_mm * h + up_mm * v


def test_pan_right_brings_a_point_right_of_centre_toward_it(loop):
    pose = loop.driver.state.pose
    point = scene_point(pose, right_mm=30.0)[None]
    before = project(pose, point)[0]
    assert before[0] > CAMERA.cx + 50  # right of the centre
    after = project(loop.move("R", 3), point)[0]
    assert CAMERA.cx < after[0] < before[0] - 10


def test_pan_left_brings_a_point_left_of_centre_toward_it(loop):
    pose = loop.driver.state.pose
    point = scene_point(pose, right_mm=-30.0)[None]
    before = project(pose, point)[0]
    after = project(loop.move("L", 3), point)[0]
    assert before[0] + 10 < after[0] < CAMERA.cx


def test_tilt_up_brings_a_point_above_centre_toward_it(loop):
    pose = loop.driver.state.pose
    point = scene_point(pose, up_mm=30.0)[None]
    before = project(pose, point)[0]
    assert before[1] < CAMERA.cy - 50  # pixel y grows downward: above the centre
    after = project(loop.move("U", 2), point)[0]
    assert before[1] + 10 < after[1] < CAMERA.cy


def test_tilt_down_brings_a_point_below_centre_toward_it(loop):
    pose = loop.driver.state.pose
    point = scene_point(pose, up_mm=-30.0)[None]
    before = project(pose, point)[0]
    after = project(loop.move("D", 2), point)[0]
    assert CAMERA.cy < after[1] < before[1] - 10


def test_zoom_in_spreads_points_apart_and_zoom_out_gathers_them(loop):
    pose = loop.driver.state.pose
    points = np.stack([scene_point(pose, right_mm=-20.0), scene_point(pose, right_mm=20.0),
                       scene_point(pose, up_mm=20.0)])  # fmt: skip

    def spread(p):
        px = project(p, points)
        return float(np.linalg.norm(px[0] - px[1]) + np.linalg.norm(px[2] - px[:2].mean(axis=0)))

    start = spread(pose)
    zoomed = spread(loop.move("I", 3))
    assert zoomed > start * 1.05
    assert spread(loop.move("O", 3)) < zoomed / 1.05
