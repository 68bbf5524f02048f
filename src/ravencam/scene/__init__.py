"""Synthetic dry-lab stereo scenes with exact ground truth.

A :class:`Scene` (peg board, blocks, graspers, distractors; arm frame, mm) is drawn at random from a
seed by :func:`random_scene`, moved by a scripted :func:`block_transfer`, rendered as a rectified
stereo pair from any :class:`~ravencam.geometry.pose.CameraPose` by :class:`Renderer`, and measured
exactly by :func:`pair_truth`. :func:`write_dataset` writes the dataset format of docs/formats.md.

Example::

    from ravencam.scene import Renderer, pair_truth, random_scene

    scene, pose = random_scene(seed=7)
    pair = Renderer().render(scene, pose)
    truth = pair_truth(scene, pair)
    truth.objects[0].left.box, pair.left.image  # (x1, y1, x2, y2) px, (720, 1280, 3) uint8 RGB
"""

from ravencam.scene.config import SceneConfig, load_scene_config
from ravencam.scene.dataset import read_truth, render_pair, write_dataset
from ravencam.scene.model import Bar, Block, Board, Glare, Grasper, Imaging, Lighting, Material, Peg, Scene
from ravencam.scene.motion import PHASES, BlockTransfer, block_transfer
from ravencam.scene.randomise import random_scene
from ravencam.scene.render import EyeRender, Renderer, StereoRender, project_points
from ravencam.scene.truth import EyeTruth, ObjectTruth, PairTruth, pair_truth, truth_detections

__all__ = [
    "Scene",
    "Board",
    "Peg",
    "Block",
    "Grasper",
    "Bar",
    "Glare",
    "Lighting",
    "Imaging",
    "Material",
    "SceneConfig",
    "load_scene_config",
    "random_scene",
    "BlockTransfer",
    "block_transfer",
    "PHASES",
    "Renderer",
    "EyeRender",
    "StereoRender",
    "project_points",
    "EyeTruth",
    "ObjectTruth",
    "PairTruth",
    "pair_truth",
    "truth_detections",
    "write_dataset",
    "read_truth",
    "render_pair",
]
