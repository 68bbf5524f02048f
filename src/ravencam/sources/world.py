"""The simulated dry lab the ``sim`` camera source (``ravencam demo``, ``drive --camera sim``) looks at.

A synthetic peg-transfer scene (``ravencam.scene``) lives in its own frame; the simulated IBIS arm lives
in the arm frame. :class:`SimWorld` ties them with one rigid map chosen so that the camera sees the scene
as the scene generator meant it when the arm stands at an *anchor* pose, a few steps away from where it
boots (the poorly placed start). Moving the arm changes the view exactly as moving a real camera would.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ravencam.config.arm import ArmGeometry
from ravencam.config.camera import CameraMount, StereoCamera
from ravencam.errors import SceneError
from ravencam.geometry.pose import CameraPose
from ravencam.ibis import kinematics as kin
from ravencam.ibis.protocol import limit_names
from ravencam.scene import (
    Renderer,
    Scene,
    SceneConfig,
    StereoRender,
    block_transfer,
    pair_truth,
    random_scene,
)
from ravencam.scene.onpolicy import RecordedPose, read_run_poses
from ravencam.scene.truth import PairTruth

__all__ = [
    "Rigid",
    "SimWorld",
    "SCENARIOS",
    "DEFAULT_START",
    "DEFAULT_OFFSET",
    "SCENARIO_OFFSETS",
    "DEMO_OFFSET",
    "demo_offset",
    "anchor_joints",
    "objects_in_view",
    "run_poses",
]

# The boot pose has the bottom servo, top servo and actuator at their limits (only I, L and R move
# from it); a surgeon's camera sits further in. The well-placed pose is tilted down, panned right and
# zoomed in from there.
DEFAULT_START = "I" * 20
DEFAULT_OFFSET = "DDDD" + "R" * 10 + "II"
# Per scenario: the displaced start is far off (objects start out of view); the others start where the
# scene was composed for, every object in view, so that keeping them in view is what they measure.
SCENARIO_OFFSETS = {"displaced": DEFAULT_OFFSET, "transfer": "", "leaving": "", "one_grasper": ""}
# The demo: a block transfer seen from a poorly placed camera (a grasper tip starts out of view).
DEMO_OFFSET = "DDD" + "R" * 5
SCENARIOS: tuple[str, ...] = ("displaced", "transfer", "leaving", "one_grasper")


def demo_offset(scenario: str, displaced: bool = True) -> str | None:
    """The pose offset the demo composes ``scenario``'s scene for: :data:`DEMO_OFFSET` from a poorly placed
    camera (``displaced``), but for ``displaced``, which has its own (:data:`SCENARIO_OFFSETS`); None for
    the scenario's own."""
    return DEMO_OFFSET if displaced and scenario != "displaced" else None


@dataclass(frozen=True)
class Rigid:
    """A rigid map ``x ↦ rotation @ x + translation`` between two frames (mm)."""

    rotation: np.ndarray
    translation: np.ndarray

    @classmethod
    def of_pose(cls, pose: CameraPose) -> Rigid:
        """Camera coordinates along (h, v, n) → the pose's frame: x = C + [h v n] · a."""
        return cls(np.column_stack(pose.basis), pose.position_mm.copy())

    def inverse(self) -> Rigid:
        return Rigid(self.rotation.T, -self.rotation.T @ self.translation)

    def __matmul__(self, other: Rigid) -> Rigid:
        return Rigid(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def points(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3)`` → ``(N, 3)``."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def pose(self, pose: CameraPose) -> CameraPose:
        h, _, n = pose.basis
        return CameraPose(self.points(pose.position_mm[None])[0], self.rotation @ n, self.rotation @ h)


def anchor_joints(offset: str, geometry: ArmGeometry = ArmGeometry()) -> kin.Joints:
    """The arm's joints after the command letters ``offset`` from its boot pose.

    Raises:
        ValueError: a step would clamp at a joint limit (the pose is not where the letters say).
    """
    joints = kin.start_joints(kin.RAVENCAM, geometry)
    for k, letter in enumerate(offset):
        joints, clamps = kin.step(joints, letter, kin.RAVENCAM, geometry)
        if clamps:
            raise ValueError(
                f"step {k} ({letter!r}) of {offset!r} clamps at {', '.join(limit_names(clamps))}"
            )
    return joints


class SimWorld:
    """A scene (possibly moving, frame by frame), the map from the arm frame into it, and a renderer.

    Args:
        scene_at: the scene of frame ``i``.
        scene_pose: the pose, in the scene's frame, that the scene was composed for.
        anchor_arm: the arm pose that sees the scene from ``scene_pose``.
        camera: the stereo camera rendered (and assumed by perception).
    """

    def __init__(
        self,
        scene_at: Callable[[int], Scene],
        scene_pose: CameraPose,
        anchor_arm: CameraPose,
        camera: StereoCamera,
        *,
        frames: int,
        name: str = "custom",
        antialias: bool = True,
    ) -> None:
        self.scene_at = scene_at
        self.frames = frames
        self.name = name
        self.camera = camera
        self.anchor_arm = anchor_arm
        # arm frame → scene frame: arm → anchor camera coordinates → scene frame
        self.scene_from_arm = Rigid.of_pose(scene_pose) @ Rigid.of_pose(anchor_arm).inverse()
        self.arm_from_scene = self.scene_from_arm.inverse()
        self.renderer = Renderer(camera, antialias=antialias)
        self.start = ""  # command letters that take the arm from its boot pose to the run's start

    @classmethod
    def scenario(
        cls,
        name: str = "transfer",  # one of SCENARIOS
        *,
        seed: int = 0,
        frames: int = 240,
        camera: StereoCamera = StereoCamera(),
        start: str = DEFAULT_START,
        offset: str | None = None,
        geometry: ArmGeometry = ArmGeometry(),
        mount: CameraMount = CameraMount(),
    ) -> SimWorld:
        """One of :data:`SCENARIOS`, from a poorly placed start. The arm is jogged by the command letters
        ``start`` from its boot pose (which sits at its joint limits) before the run; the scene is
        composed for the pose ``offset`` further on (default: :data:`SCENARIO_OFFSETS`), as the camera on
        ``mount`` sees it from there. The scene is
        the first one drawn from ``seed``, ``seed + 1000``, … whose objects are all in view from there.

        - ``displaced``: a still scene; the camera must settle on it.
        - ``transfer``: the right grasper carries a block to a free peg over ``frames`` frames.
        - ``leaving``: the left grasper withdraws out of the view and comes back.
        - ``one_grasper``: a transfer with the left grasper gone.
        """
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
        offset = SCENARIO_OFFSETS[name] if offset is None else offset
        anchor = kin.pose_of_joints(anchor_joints(start + offset, geometry), geometry)
        anchor = anchor.with_mount(mount.translation_mm, mount.rotation_rad)
        # a working distance in the paper's regime (its images show the board some 20–30 cm away)
        config = SceneConfig(
            camera=camera,
            blocks=(2, 4),
            p_block_held=0.0,
            p_bar=0.0,
            view_margin=0.0,
            distance_mm=(200.0, 300.0),
        )
        for attempt in range(50):
            scene, scene_pose = random_scene(config, seed + 1000 * attempt)
            probe = cls(lambda i, scene=scene: scene, scene_pose, anchor, camera, frames=1, antialias=False)
            if all(objects_in_view(probe.render(0, anchor)[1], margin=0.05)):
                break
        if name == "one_grasper":
            scene = replace(scene, graspers=tuple(g for g in scene.graspers if g.label != "left_grasper"))
        if name in ("transfer", "one_grasper"):
            motion = block_transfer(scene, grasper="right_grasper", frames=frames)
            scene_at = motion.scene_at
        elif name == "leaving":
            scene_at = _withdrawal(scene, "left_grasper", frames)
        else:
            scene_at = lambda i: scene  # noqa: E731
        world = cls(scene_at, scene_pose, anchor, camera, frames=frames, name=name)
        world.start = start
        return world

    def scene_pose(self, pose_arm: CameraPose) -> CameraPose:
        """Where an arm-frame camera pose is in the scene's frame."""
        return self.scene_from_arm.pose(pose_arm)

    def render(
        self, frame: int, pose_arm: CameraPose, noise_seed: int | None = None
    ) -> tuple[StereoRender, PairTruth]:
        """The stereo pair seen from ``pose_arm`` at frame ``frame`` (clamped to the run), and its truth.

        Truth positions (``reference_mm``, ``tip_mm``) are returned in the **arm** frame.
        """
        i = min(max(frame, 0), self.frames - 1)
        return self.view(self.scene_at(i), pose_arm, i if noise_seed is None else noise_seed)

    def view(self, scene: Scene, pose_arm: CameraPose, noise_seed: int) -> tuple[StereoRender, PairTruth]:
        """``scene`` (in the scene's frame) seen from the arm-frame camera pose ``pose_arm``, and its truth
        in the arm frame."""
        render = self.renderer.render(scene, self.scene_pose(pose_arm), noise_seed=noise_seed)
        truth = pair_truth(scene, render)
        objects = tuple(
            replace(
                o,
                reference_mm=self.arm_from_scene.points(o.reference_mm[None])[0],
                tip_mm=None if o.tip_mm is None else self.arm_from_scene.points(o.tip_mm[None])[0],
            )
            for o in truth.objects
        )
        return render, replace(truth, pose=pose_arm, objects=objects)


def _withdrawal(scene: Scene, label: str, frames: int, withdraw_mm: float = 70.0) -> Callable[[int], Scene]:
    """The grasper ``label`` backs out along its shaft for the middle third of the frames, then returns."""
    gi = next(i for i, g in enumerate(scene.graspers) if g.label == label)
    g0 = scene.graspers[gi]

    def scene_at(i: int) -> Scene:
        t = i / max(1, frames - 1)
        out = min(1.0, max(0.0, 3 * t - 1)) if t < 2 / 3 else max(0.0, 3 - 3 * t) * 1.0
        s = out * out * (3 - 2 * out)
        g = replace(g0, tip_mm=g0.tip_mm - s * withdraw_mm * np.asarray(g0.axis, float))
        return replace(scene, graspers=tuple(g if k == gi else x for k, x in enumerate(scene.graspers)))

    return scene_at


def _inside(px, camera: StereoCamera, margin_px: float) -> bool:
    x, y = px
    return margin_px <= x <= camera.width - margin_px and margin_px <= y <= camera.height - margin_px


def objects_in_view(truth: PairTruth, margin: float = 0.02) -> list[bool]:
    """Per object: fully in view in both eyes — its reference point (grasper tip, block centre) inside
    the image by ``margin`` of the width, and a block's silhouette not cut by the border."""
    cam = truth.camera
    m = margin * cam.width
    out = []
    for obj in truth.objects:
        ok = True
        for name in ("left", "right"):
            et = obj.eye(name)
            ref = et.tip_px if et.tip_px is not None else et.centre_px
            ok &= _inside(ref, cam, m) and not (obj.tip_mm is None and et.truncated)
        out.append(bool(ok))
    return out


def run_poses(
    path: str | Path,
    *,
    scenario: str | None = "transfer",
    seed: int = 0,
    displaced: bool = True,
) -> list[RecordedPose]:
    """The poses of a run log with their scene-frame views.

    ``scenario`` / ``seed`` / ``displaced`` name the simulated run that wrote the log (as ``ravencam demo
    --scenario --seed --displaced/--composed``); its world maps arm-frame poses into the scene's frame.
    ``scenario=None``: the poses are already in the scene's frame (a real arm's run, with the scene config's
    board placed in the arm frame, or ``bench/loop_views.py --poses-out``).
    """
    poses = read_run_poses(path)
    if scenario is None:
        return [RecordedPose(str(path), n, p, p) for n, p in poses]
    if scenario not in SCENARIOS:
        raise SceneError(f"run scenario {scenario!r}: expected one of {', '.join(SCENARIOS)}")
    world = SimWorld.scenario(
        scenario, seed=seed, frames=240, offset=demo_offset(scenario, displaced)
    )  # the map needs no frames
    return [RecordedPose(str(path), n, p, world.scene_pose(p)) for n, p in poses]
