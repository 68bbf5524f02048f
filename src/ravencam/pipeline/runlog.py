"""The run log: one writer (:class:`RunLog`, a loop observer) and one reader (:func:`read_run_log`) for
the JSONL log that ``drive --record``, ``demo`` and ``replay`` share, and the annotated frames beside it.

Each step is one line, :meth:`~ravencam.pipeline.loop.StepRecord.to_json`, flushed as it is written (a
killed run loses at most the line being written). The figures of a run (:mod:`ravencam.pipeline.metrics`)
are computed from these lines, live and in ``replay`` alike, so both print the same.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ravencam.config.settings import Settings
from ravencam.errors import InputError
from ravencam.outputs import open_output, output_dir
from ravencam.pipeline.loop import StepRecord

__all__ = ["RunLog", "AnnotatedFrames", "LoggedStep", "read_run_log", "replay_run"]


class RunLog:
    """A loop observer writing ``folder/run.jsonl``: one line per step.

    Raises (from :meth:`on_start`, :meth:`on_step`): :class:`~ravencam.errors.OutputError` — the log
    exists (without ``overwrite``), is a symlink, or cannot be written (a full disk, a name too long):
    the loop then stops recording and holds the arm.
    """

    def __init__(self, folder: Path, *, overwrite: bool = False) -> None:
        self.folder = Path(folder)
        self.path = self.folder / "run.jsonl"
        self.overwrite = overwrite
        self.files: list[Path] = []
        self._file = None

    def on_start(self, info: dict[str, Any]) -> None:
        output_dir(self.folder, what="record folder")
        self._file = open_output(self.path, "w", what="run log", overwrite=self.overwrite)
        self.files.append(self.path)

    def on_step(self, step: StepRecord, frame: Any) -> None:
        self._file.write_line(json.dumps(step.line) + "\n")  # flushed: a kill loses at most this line

    def on_end(self, summary: dict[str, Any]) -> None:
        if self._file is not None:
            try:
                self._file.close()
            except OSError:  # already reported by the write that failed
                pass
            self._file = None


class AnnotatedFrames:
    """A loop observer writing the annotated left eye every ``every`` steps (and, with ``video``, every
    step into ``run.avi`` and a ``run.gif`` at the end where Pillow is installed).

    ``name`` formats the step index into a file name; ``scale`` shrinks the images; ``caption(step)``
    gives the text drawn on each.
    """

    def __init__(
        self,
        folder: Path,
        settings: Settings,
        every: int,
        *,
        name: str = "step_{:05d}.jpg",
        scale: float = 1.0,
        video: bool = False,
        last: int | None = None,
        caption: Callable[[StepRecord], str] | None = None,
        overwrite: bool = False,
    ) -> None:
        self.folder, self.settings, self.every = Path(folder), settings, every
        self.name, self.scale, self.video, self.last = name, scale, video, last
        self.caption = caption or (lambda step: f"step {step.index}  sent: {step.sent or '-'}")
        self.overwrite = overwrite
        self.files: list[Path] = []
        self._video = None
        self._gif: list[Any] = []

    def on_start(self, info: dict[str, Any]) -> None:
        pass

    def on_step(self, step: StepRecord, frame: Any) -> None:
        import cv2

        from ravencam.pipeline.annotate import annotate_left
        from ravencam.sources.images import write_image

        wanted = self.every and (step.index % self.every == 0 or step.index == self.last)
        if not (wanted or self.video):
            return
        img = annotate_left(frame.left, step.analysis, self.settings, self.caption(step))
        if self.scale != 1.0:
            size = (int(img.shape[1] * self.scale), int(img.shape[0] * self.scale))
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        if self.video:
            if self._video is None:
                path = self.folder / "run.avi"
                open_output(
                    path, "wb", what="video", overwrite=self.overwrite
                ).close()  # no link, no overwrite
                self._video = cv2.VideoWriter(
                    str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (img.shape[1], img.shape[0])
                )
                self.files.append(path)
            self._video.write(img)
            if step.index % 3 == 0:
                self._gif.append(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2))[:, :, ::-1])
        if wanted:
            path = self.folder / self.name.format(step.index)
            write_image(path, img, what="annotated frame", overwrite=self.overwrite)
            self.files.append(path)

    def on_end(self, summary: dict[str, Any]) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None
        if self._gif:
            try:
                from PIL import Image
            except ImportError:  # Pillow is optional; the AVI is always written
                return
            path = self.folder / "run.gif"
            images = [Image.fromarray(f) for f in self._gif]
            with open_output(path, "wb", what="animation", overwrite=self.overwrite) as out:
                images[0].save(
                    out, format="GIF", save_all=True, append_images=images[1:], duration=200, loop=0
                )
            self.files.append(path)


def read_run_log(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """The step records of a JSONL run log, and how many lines could not be read (a run killed mid-write
    leaves at most its last line cut)."""
    from ravencam.formats import read_input

    path = Path(path)
    lines = read_input(path, "run log", "run log (run.jsonl)").splitlines()
    records, bad = [], 0
    for line in lines:
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if isinstance(rec, dict) and "index" in rec and "t_s" in rec:
            records.append(rec)
        else:
            bad += 1
    if not records:
        raise InputError(
            f"{path}: no step records (lines with 't_s' and 'index'); is it a `ravencam drive --record` log?"
        )
    return records, bad


class LoggedStep:
    """A recorded step as :func:`replay_run` gives it to observers: ``index``, ``t_s``, ``sent``,
    ``refused`` and ``line`` (the log's dict), as a live :class:`StepRecord` has them."""

    def __init__(self, line: dict[str, Any]) -> None:
        self.line = line
        self.index, self.t_s = line["index"], line["t_s"]
        self.sent, self.refused = line.get("sent", ""), line.get("refused")


def replay_run(
    path: str | Path, settings: Settings = Settings(), observers: Iterable[Any] = ()
) -> tuple[dict[str, Any], int]:
    """Re-score a recorded run: its figures (as the live run printed them) and its unreadable lines.

    ``observers`` see the recorded steps as the live loop's observers saw them: ``on_step`` gets a
    :class:`LoggedStep` and ``frame`` None (a log holds no images).
    """
    from ravencam.pipeline.metrics import closed_loop_metrics

    records, bad = read_run_log(path)
    observers = list(observers)
    for obs in observers:
        obs.on_start({"source": str(path), "replay": True})
    for line in records:
        step = LoggedStep(line)
        for obs in observers:
            obs.on_step(step, None)
    metrics = closed_loop_metrics(records, settings)
    for obs in observers:
        obs.on_end({"metrics": metrics, "unreadable_lines": bad})
    return metrics, bad
