"""Wiring of the layers: one frame (``analyze_frame``) today; the closed loop builds on it."""

from ravencam.pipeline.frame import FrameAnalysis, analyze_frame

__all__ = ["FrameAnalysis", "analyze_frame"]
