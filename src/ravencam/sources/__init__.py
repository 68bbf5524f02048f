"""Camera sources and stereo rectification: raw frames in, rectified pairs and their camera model out."""

from ravencam.sources.rectify import Eye, Rectifier

__all__ = ["Rectifier", "Eye"]
