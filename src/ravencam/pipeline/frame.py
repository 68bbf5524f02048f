"""One frame through the pure layers: detections → pairing → triangulation → proposal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ravencam.config.settings import Settings
from ravencam.control.proposal import Proposal
from ravencam.control.rules import decide
from ravencam.geometry.detections import StereoDetections
from ravencam.geometry.pairing import PairingResult, pair_stereo
from ravencam.geometry.plane import ImagePlane, image_plane
from ravencam.geometry.pose import CameraPose
from ravencam.geometry.triangulation import Triangulation, triangulate

__all__ = ["FrameAnalysis", "analyze_frame", "camera_pose_of"]


@dataclass(frozen=True)
class FrameAnalysis:
    """Every intermediate of one frame, so a user can see why the camera would move."""

    detections: StereoDetections
    pose: CameraPose
    pairing: PairingResult
    triangulation: Triangulation
    labels: tuple[str, ...]
    weights: np.ndarray
    plane: ImagePlane | None
    proposal: Proposal

    @property
    def objects(self) -> list[dict]:
        """The triangulated objects: label, weight, arm-frame position and depth."""
        out = []
        for k in range(len(self.pairing.pairs)):
            if self.triangulation.valid[k]:
                out.append(
                    {
                        "label": self.labels[k],
                        "weight": float(self.weights[k]),
                        "position_mm": self.triangulation.points_arm[k].tolist(),
                        "depth_mm": float(self.triangulation.depth_mm[k]),
                        "disparity_px": float(self.triangulation.disparity_px[k]),
                    }
                )
        return out

    def to_json(self) -> dict:
        plane = None
        if self.plane is not None:
            plane = {
                "d_cam_mm": self.plane.d_cam_mm,
                "origin_mm": self.plane.origin_arm.tolist(),
                "centroid_mm": self.plane.centroid_arm.tolist(),
                "centroid_uv_mm": self.plane.centroid_uv_mm.tolist(),
                "uv_mm": self.plane.uv_mm.tolist(),
                "mean_radius_mm": self.plane.mean_radius_mm,
            }
        return {
            "pose": self.pose.to_json(),
            "pairs": [
                {
                    "left": p.left,
                    "right": p.right,
                    "label": p.label,
                    "left_px": list(p.left_px),
                    "right_px": list(p.right_px),
                }
                for p in self.pairing.pairs
            ],
            "unmatched": [
                {"eye": u.eye, "index": u.index, "label": u.label, "reason": u.reason}
                for u in self.pairing.unmatched
            ],
            "objects": self.objects,
            "plane": plane,
            "proposal": self.proposal.to_json(),
            "commands": self.proposal.commands,
        }


def camera_pose_of(arm_pose: CameraPose, settings: Settings) -> CameraPose:
    """The camera's pose: the arm's reported pose with the configured mount (``mount.*``) applied."""
    return arm_pose.with_mount(settings.mount.translation_mm, settings.mount.rotation_rad)


def analyze_frame(
    detections: StereoDetections,
    pose: CameraPose | None = None,
    settings: Settings = Settings(),
    *,
    camera_pose: CameraPose | None = None,
) -> FrameAnalysis:
    """Pair, triangulate and apply the rules to one stereo pair's detections.

    ``pose`` is what the arm reports; the configured camera mount is applied to it here. Give
    ``camera_pose`` instead where the camera's own pose is known (the loop, which logs it; a rendered
    dataset, whose truth is the camera's pose): the mount is then not applied again.
    """
    if camera_pose is not None and pose is not None:
        raise ValueError("give the arm's pose or the camera's pose, not both")
    if camera_pose is None:
        camera_pose = camera_pose_of(pose or CameraPose.identity(), settings)
    pose = camera_pose
    camera = settings.camera
    pairing = pair_stereo(detections.left, detections.right, camera, settings.classes, settings.pairing)
    left_px, right_px = pairing.pixel_arrays()
    tri = triangulate(left_px, right_px, camera, pose, settings.triangulation.row)
    labels = tuple(p.label for p in pairing.pairs)
    class_weights = settings.class_weights  # read once: a pydantic attribute per object adds up per frame
    weights = np.array([class_weights.get(label, 1.0) for label in labels], dtype=np.float64)
    keep = tri.valid & (weights > 0)
    plane = None
    if keep.any():
        valid = tri.valid
        points, w = (tri.points_arm, weights) if valid.all() else (tri.points_arm[valid], weights[valid])
        plane = image_plane(points, pose, w, settings.control.projection)
        proposal = decide(plane, settings.control, camera)
    else:
        reason = "no paired objects" if not tri.valid.any() else "every paired object has weight 0"
        proposal = Proposal(note=reason)
    return FrameAnalysis(detections, pose, pairing, tri, labels, weights, plane, proposal)
