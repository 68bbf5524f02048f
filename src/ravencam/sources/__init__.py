"""Camera sources and stereo rectification: raw frames in, rectified pairs and their camera model out."""

from ravencam.sources.frames import CameraSource, StereoFrame
from ravencam.sources.pairs import PairFolderSource
from ravencam.sources.rectify import Eye, Rectifier
from ravencam.sources.sidebyside import SideBySideSource
from ravencam.sources.sim import SimCamera
from ravencam.sources.spec import open_camera, probe_camera

__all__ = [
    "Rectifier",
    "Eye",
    "StereoFrame",
    "CameraSource",
    "open_camera",
    "probe_camera",
    "SideBySideSource",
    "PairFolderSource",
    "SimCamera",
]
