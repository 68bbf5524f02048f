"""Stereo pairs from a folder: ``left/`` and ``right/`` images paired by file name (what ``ravencam
synth`` writes), delivered in sorted name order."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ravencam.config.camera import StereoCalibration, StereoCamera
from ravencam.errors import InputError, SourceError
from ravencam.sources.frames import Clock, SourceBase, StereoFrame, check_eye_size
from ravencam.sources.images import IMAGE_SUFFIXES, read_image
from ravencam.sources.rectify import Rectifier

__all__ = ["PairFolderSource", "IMAGE_SUFFIXES", "dataset_camera"]


def dataset_camera(root: Path) -> StereoCamera | None:
    """The camera a ``ravencam synth`` dataset was rendered with (from its ``synth.json``), else None."""
    manifest = root / "synth.json"
    if not manifest.is_file():
        return None
    try:
        return StereoCamera(**json.loads(manifest.read_text(encoding="utf-8"))["config"]["camera"])
    except (OSError, ValueError, KeyError, TypeError, ValidationError) as err:
        raise SourceError(f"{manifest}: cannot read the dataset's camera ({err})") from err


def _images(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


class PairFolderSource(SourceBase):
    """The pairs of ``root/left/NAME`` and ``root/right/NAME``, sorted by NAME; ends after the last.

    The camera model is ``camera``, else (calibration aside) the one in a synth dataset's
    ``synth.json``, else the default ZED Mini. With ``calibration`` the images are raw and rectified.
    """

    def __init__(
        self,
        root: str | Path,
        spec: str | None = None,
        *,
        camera: StereoCamera | None = None,
        calibration: StereoCalibration | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        root = Path(root)
        super().__init__(spec or f"pairs:{root}", clock)
        if not root.is_dir():
            what = "is a file, not a folder" if root.exists() else "not found"
            raise SourceError(
                f"camera '{self.spec}': {root} {what}; give a folder holding left/ and right/ images"
            )
        for eye in ("left", "right"):
            if not (root / eye).is_dir():
                raise SourceError(
                    f"camera '{self.spec}': {root} has no {eye}/ folder; a pairs folder holds left/ and "
                    "right/ images paired by file name"
                )
        left, right = _images(root / "left"), _images(root / "right")
        if not left:
            raise SourceError(
                f"camera '{self.spec}': {root / 'left'} holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})"
            )
        unpaired = sorted(set(left) ^ set(right))
        if unpaired:
            name = unpaired[0]
            have, lack = ("left", "right") if name in left else ("right", "left")
            raise SourceError(
                f"camera '{self.spec}': {root / have / name} has no partner {root / lack / name} "
                f"({len(unpaired)} unpaired image(s)); every pair needs the same file name in both folders"
            )
        self.root = root
        self.names = left
        self.rectifier = Rectifier(calibration) if calibration is not None else None
        if self.rectifier is not None:
            self.camera = self.rectifier.camera
            self._raw_camera = StereoCamera(width=calibration.width, height=calibration.height)
        else:
            self.camera = camera or dataset_camera(root) or StereoCamera()
            self._raw_camera = self.camera

    def __len__(self) -> int:
        return len(self.names)

    def read(self) -> StereoFrame | None:
        if self.closed or self._next_index >= len(self.names):
            return None
        name = self.names[self._next_index]
        t_s = self.clock()
        left, right = (self._load(self.root / eye / name) for eye in ("left", "right"))
        if self.rectifier is not None:
            left, right = self.rectifier.rectify(left, right)
        return self._frame(left, right, t_s, str(self.root / "left" / name))

    def _load(self, path: Path) -> np.ndarray:
        try:
            image = read_image(path)
        except InputError as err:
            raise SourceError(
                f"camera '{self.spec}': cannot read {path} as an image; replace or remove it"
            ) from err
        check_eye_size(
            self.spec,
            str(path),
            image,
            self._raw_camera,
            "give the camera model of these images (--config) or resize them",
        )
        return image
