"""Real steps for the view's tests: the closed loop on the rendered scene, its records fed to a hub."""

from __future__ import annotations

import time

import pytest

from ravencam.config.settings import Settings
from ravencam.ibis import kinematics as kin
from ravencam.ibis.sim import ArmSimulator
from ravencam.pipeline.controls import LoopControls
from ravencam.pipeline.loop import DriveLoop
from ravencam.scene import truth_detections
from ravencam.sources.frames import StereoFrame
from ravencam.sources.world import SimWorld, objects_in_view


class Feeder:
    """Steps the loop over the simulated scene (truth perception, the arm simulator's pose), one call at
    a time, handing the start info, every step and frame to ``observer`` as ``run_drive`` does."""

    def __init__(self, observer, settings: Settings, autonomy: str = "shadow") -> None:
        self.settings = settings
        self.observer = observer
        self.world = SimWorld.scenario("transfer", frames=400, camera=settings.camera)
        self.sim = ArmSimulator("framed", geometry=settings.arm.geometry)
        for letter in self.world.start:
            self.sim.move(letter)
        self.controls = LoopControls(autonomy)
        self.loop = DriveLoop(settings, None, controls=self.controls)
        self.i = 0
        observer.on_start(
            {
                "perception": "renderer ground truth",
                "source": "sim",
                "settings": settings,
                "controls": self.controls,
            }
        )

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            pose = kin.pose_of_joints(self.sim.joints, self.settings.arm.geometry)
            render, truth = self.world.render(self.i, pose)
            frame = StereoFrame(render.left.image, render.right.image, time.monotonic(), self.i, "sim", truth)
            record = self.loop.step(frame, lambda f: truth_detections(f.truth), pose=pose)
            record.in_view = objects_in_view(truth)
            self.observer.on_step(record, frame)
            self.i += 1


@pytest.fixture(scope="session")
def settings() -> Settings:
    return Settings()


@pytest.fixture
def feeder_of(settings):
    def make(observer, autonomy: str = "shadow") -> Feeder:
        return Feeder(observer, settings, autonomy)

    return make


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory):
    """A short demo run written to disk (run.jsonl, run.avi, annotated PNGs), as ``ravencam demo`` does."""
    from ravencam.pipeline.demo import run_simulated

    out = tmp_path_factory.mktemp("recorded")
    run_simulated("transfer", steps=12, out_dir=out, annotate_every=5)
    return out
