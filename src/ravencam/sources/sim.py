"""The rendered camera: each frame is :class:`~ravencam.scene.Renderer`'s view of the scene of that
frame from the pose the camera has at that moment, so moving the (simulated) arm changes the view.

It is the ``sim`` source of :func:`~ravencam.sources.spec.open_camera`, the camera of ``ravencam demo`` and
``ravencam drive --camera sim``. Its frames carry their exact truth (:attr:`StereoFrame.truth`), from which
:func:`~ravencam.scene.truth_detections` gives what a perfect detector would report.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from ravencam.config.camera import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.scene import Renderer, Scene, StereoRender, pair_truth
from ravencam.sources.frames import Clock, SourceBase, StereoFrame
from ravencam.sources.world import SimWorld

__all__ = ["SimCamera", "PoseProvider", "SceneProvider", "SIM_FPS", "timed_scenes"]

PoseProvider = Callable[[], CameraPose]
SceneProvider = Callable[[int], "Scene | None"]


class SimCamera(SourceBase):
    """Frames rendered from ``pose()`` of ``scene(index)``; ends when ``scene`` returns None.

    With ``world`` (a :class:`~ravencam.sources.world.SimWorld`), ``pose()`` is the camera's pose in the
    arm frame, the scenes are the world's (the last one held after its last frame) unless ``scene`` is
    given, and truth is in the arm frame; without, the scene's frame is the arm frame.

    Frame ``k`` is rendered with sensor noise seed ``k`` (deterministic). ``t_s`` is the clock when
    the pose was sampled: the instant the frame shows. ``last_scene`` and ``last_render`` keep the
    latest frame's scene and :class:`~ravencam.scene.StereoRender` (its pose, per-eye instance maps).
    With ``with_coverage`` (the default) each frame carries its :class:`~ravencam.scene.PairTruth`.

    Example::

        transfer = block_transfer(scene, frames=120)
        cam = SimCamera(lambda: arm.pose(), lambda k: transfer.scene_at(k) if k < len(transfer) else None)
    """

    def __init__(
        self,
        pose: PoseProvider,
        scene: SceneProvider | None = None,
        *,
        world: SimWorld | None = None,
        camera: StereoCamera | None = None,
        renderer: Renderer | None = None,
        with_coverage: bool = True,
        clock: Clock = time.monotonic,
        spec: str = "sim",
    ) -> None:
        super().__init__(spec, clock)
        if world is not None:
            renderer = world.renderer
            if scene is None:
                scene = lambda k: world.scene_at(min(k, world.frames - 1))  # noqa: E731
        if scene is None:
            raise ValueError("SimCamera needs a scene provider or a world")
        self.renderer = renderer if renderer is not None else Renderer(camera)
        self.camera = self.renderer.camera
        self.world = world
        self._pose, self._scene = pose, scene
        self.with_coverage = with_coverage or world is not None
        self.last_scene: Scene | None = None
        self.last_render: StereoRender | None = None

    def read(self) -> StereoFrame | None:
        if self.closed:
            return None
        k = self._next_index
        scene = self._scene(k)
        if scene is None:
            return None
        t_s = self.clock()
        if self.world is not None:
            render, truth = self.world.view(scene, self._pose(), noise_seed=k)
        else:
            render = self.renderer.render(scene, self._pose(), noise_seed=k, want_coverage=self.with_coverage)
            truth = pair_truth(scene, render) if self.with_coverage else None
        self.last_scene, self.last_render = scene, render
        return self._frame(render.left.image, render.right.image, t_s, truth=truth)


SIM_FPS = 10.0  # the rate a simulated world's script is written at: frame k shows at k / SIM_FPS s


def timed_scenes(world: SimWorld, clock: Clock = time.monotonic, fps: float = SIM_FPS) -> SceneProvider:
    """A scene provider keyed to time, not to frames read (latency-faithful simulation, docs/closed-loop.md):
    the world's script frame ``int((t − t0) · fps)`` at the clock's time ``t`` (``t0``: the first call),
    so the scene moves on while perception works; None once the script is over (the source ends)."""
    t0: float | None = None

    def scene(_index: int) -> Scene | None:
        nonlocal t0
        now = clock()
        if t0 is None:
            t0 = now
        k = int((now - t0) * fps)
        return world.scene_at(k) if k < world.frames else None

    return scene
