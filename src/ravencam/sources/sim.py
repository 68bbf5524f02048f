"""The rendered camera: each frame is :class:`~ravencam.scene.Renderer`'s view of the scene of that
frame from the pose the camera has at that moment, so moving the (simulated) arm changes the view."""

from __future__ import annotations

import time
from collections.abc import Callable

from ravencam.config.camera import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.scene import Renderer, Scene, StereoRender
from ravencam.sources.frames import Clock, SourceBase, StereoFrame

__all__ = ["SimCamera", "PoseProvider", "SceneProvider"]

PoseProvider = Callable[[], CameraPose]
SceneProvider = Callable[[int], "Scene | None"]


class SimCamera(SourceBase):
    """Frames rendered from ``pose()`` of ``scene(index)``; ends when ``scene`` returns None.

    Frame ``k`` is rendered with sensor noise seed ``k`` (deterministic). ``t_s`` is the clock when
    the pose was sampled: the instant the frame shows. ``last_scene`` and ``last_render`` keep the
    latest frame's scene and :class:`~ravencam.scene.StereoRender` (its pose, per-eye instance maps),
    from which :func:`~ravencam.scene.pair_truth` gives ground-truth detections.

    Example::

        transfer = block_transfer(scene, frames=120)
        cam = SimCamera(lambda: arm.pose(), lambda k: transfer.scene_at(k) if k < len(transfer) else None)
    """

    def __init__(
        self,
        pose: PoseProvider,
        scene: SceneProvider,
        *,
        camera: StereoCamera | None = None,
        renderer: Renderer | None = None,
        with_coverage: bool = True,
        clock: Clock = time.monotonic,
        spec: str = "sim",
    ) -> None:
        super().__init__(spec, clock)
        self.renderer = renderer if renderer is not None else Renderer(camera)
        self.camera = self.renderer.camera
        self._pose, self._scene = pose, scene
        self.with_coverage = with_coverage
        self.last_scene: Scene | None = None
        self.last_render: StereoRender | None = None

    def read(self) -> StereoFrame | None:
        if self.closed:
            return None
        scene = self._scene(self._next_index)
        if scene is None:
            return None
        t_s = self.clock()
        render = self.renderer.render(
            scene, self._pose(), noise_seed=self._next_index, want_coverage=self.with_coverage
        )
        self.last_scene, self.last_render = scene, render
        return self._frame(render.left.image, render.right.image, t_s)
