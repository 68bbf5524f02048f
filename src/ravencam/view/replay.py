"""A recorded run as a view source: ``ravencam replay RUN.jsonl --view`` scrubs it step by step.

The run log has no images. The left eye comes from what the run wrote beside the log: ``run.avi`` (every
step's annotated left eye, as ``ravencam demo`` writes it) when it has one frame per step, else the
step's own annotated frame (``step_NNNN.png`` of demo, ``step_NNNNN.jpg`` of ``drive --annotate-every``)
where there is one, else a schematic of the logged detections. The right eye is always the schematic.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ravencam.view.frames import encode_jpeg, schematic
from ravencam.view.hub import RunFigures, Snapshot

__all__ = ["ReplayRun"]


class ReplayRun:
    """The steps of a run log (``records``, from :func:`~ravencam.pipeline.runlog.read_run_log`)."""

    def __init__(self, log_path: Path, records: list[dict[str, Any]], settings: Any) -> None:
        from ravencam.pipeline.metrics import closed_loop_metrics

        self.log_path = Path(log_path)
        self.records = records
        self.settings = settings
        self.metrics = closed_loop_metrics(records, settings)
        self._lock = threading.Lock()
        self._video = None
        self._jpegs: dict[tuple[int, str], bytes] = {}
        self._figures: list[dict[str, Any]] | None = None
        video = self.log_path.with_name("run.avi")
        if video.is_file():
            cap = cv2.VideoCapture(str(video))
            if cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(records):
                self._video = cap
            else:
                cap.release()
        self.images = "run.avi" if self._video is not None else "step frames where recorded"
        self.info = {
            "mode": "replay",
            "log": str(self.log_path),
            "steps": len(records),
            "images": self.images,
        }

    def __len__(self) -> int:
        return len(self.records)

    def close(self) -> None:
        with self._lock:
            if self._video is not None:
                self._video.release()
                self._video = None

    def figures_at(self, i: int) -> dict[str, Any]:
        """The run's figures up to and including step ``i`` (what the page showed live at that step)."""
        with self._lock:
            if self._figures is None:  # once, on first use: one pass over the run
                fig, self._figures = RunFigures(self.settings), []
                for line in self.records:
                    fig.add(line)
                    self._figures.append(fig.to_json())
        return self._figures[i]

    def _left(self, i: int) -> np.ndarray | None:
        index = self.records[i].get("index", i)
        with self._lock:
            if self._video is not None:
                self._video.set(cv2.CAP_PROP_POS_FRAMES, i)
                ok, img = self._video.read()
                if ok:
                    return img
        for name in (f"step_{index:04d}.png", f"step_{index:05d}.jpg"):
            path = self.log_path.with_name(name)
            if path.is_file():
                img = cv2.imread(str(path))
                if img is not None:
                    return img
        return None

    def jpeg(self, i: int, eye: str) -> bytes:
        key = (i, eye)
        if key in self._jpegs:
            return self._jpegs[key]
        img = self._left(i) if eye == "left" else None
        if img is None:
            img = schematic(self.records[i], eye, self.settings)
        jpeg = self._jpegs[key] = encode_jpeg(img)
        while len(self._jpegs) > 64:  # the last steps scrubbed
            del self._jpegs[next(iter(self._jpegs))]
        return jpeg

    def at(self, i: int) -> Snapshot:
        """Step ``i`` (0 … len − 1) as a snapshot."""
        line = self.records[i]
        return Snapshot(i, lambda: line, lambda eye: None)
