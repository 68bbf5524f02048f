"""Scene tests' helpers: hand-built scenes whose geometry the test controls."""

import numpy as np

from ravencam.geometry.pose import CameraPose
from ravencam.scene import Block, Board, Grasper, Imaging, Material, Scene
from ravencam.scene.model import UP

BOARD_Y = -150.0


def plain_board(size_mm=(400.0, 300.0)) -> Board:
    texture = np.full((int(size_mm[1]), int(size_mm[0]), 3), 180, np.uint8)
    return Board(np.array([300.0, BOARD_Y, 0.0]), size_mm, texture)


def looking_down(distance_mm: float, at=(300.0, BOARD_Y, 0.0)) -> CameraPose:
    """A camera ``distance_mm`` straight above ``at`` (h = +z, so the image's right is arm +z)."""
    at = np.asarray(at, float)
    return CameraPose(at + distance_mm * UP, -UP, np.array([0.0, 0.0, 1.0]))


def block_at(base, label="red_block", side=16.0, height=9.0, yaw=0.3) -> Block:
    return Block.resting(label, np.asarray(base, float), yaw, side, height, Material((0.8, 0.1, 0.1)))


def scene_of(blocks=(), graspers=(), **kw) -> Scene:
    """A scene without noise, blur or vignetting, so pixels are exactly what geometry says."""
    quiet = Imaging(exposure=1.0, vignetting=0.0, blur_sigma_px=0.0, noise_sigma=0.0)
    return Scene(plain_board(), blocks=tuple(blocks), graspers=tuple(graspers), imaging=quiet, **kw)


def grasper_at(tip, axis=(0.2, -0.5, -1.0), opening=0.0, label="right_grasper", roll=0.0) -> Grasper:
    axis = np.asarray(axis, float)
    return Grasper(label, np.asarray(tip, float), axis / np.linalg.norm(axis), roll, opening)
