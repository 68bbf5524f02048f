"""The survey's confusion matrices as one PNG, laid out like the paper's Fig. 5: one row per axis
(zoom, tilt, pan), one column per proposal source (perception, then ground truth). Drawn with OpenCV
(no plotting library needed); cells are shaded by their share of the row (the desired command)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ravencam.errors import InputError
from ravencam.evaluation.survey import AXES, AxisResult, SurveyResult, format_share

__all__ = ["confusion_figure", "write_confusion_figure", "SOURCE_TITLES"]

SOURCE_TITLES = {"perception": "from perception", "truth": "from ground truth"}
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_CELL = 72
_LEFT, _TOP, _PAD = 96, 96, 24
_INK = (30, 30, 30)  # RGB
_LOW, _HIGH = np.array([247.0, 251.0, 255.0]), np.array([8.0, 69.0, 148.0])  # white → dark blue


def _text(
    image: np.ndarray,
    text: str,
    org: tuple[int, int],
    scale: float = 0.5,
    colour=_INK,
    centre: bool = False,
    thickness: int = 1,
) -> None:
    if centre:
        (w, h), _ = cv2.getTextSize(text, _FONT, scale, thickness)
        org = (org[0] - w // 2, org[1] + h // 2)
    cv2.putText(image, text, org, _FONT, scale, colour, thickness, cv2.LINE_AA)


def _panel(result: AxisResult, source: str) -> np.ndarray:
    k = len(result.labels)
    width, height = _LEFT + k * _CELL + _PAD, _TOP + k * _CELL + _PAD
    panel = np.full((height, width, 3), 255, np.uint8)
    kappa = "-" if result.kappa is None else f"{result.kappa:.2f}"
    _text(panel, f"{result.axis} {SOURCE_TITLES.get(source, 'from ' + source)}", (8, 20), 0.55, thickness=1)
    excluded = f", {result.excluded_ties} tie(s) out" if result.excluded_ties else ""
    _text(
        panel,
        f"agree {format_share(result.agreement).replace(' %', '%')}, kappa {kappa}, "
        f"n {result.pairs}{excluded}",
        (8, 42),
        0.42,
    )
    _text(panel, "proposed", (_LEFT + k * _CELL // 2, 62), 0.45, centre=True)
    _text(panel, "desired", (6, _TOP - 10), 0.45)
    rows = result.matrix.sum(axis=1)
    for j, label in enumerate(result.labels):
        _text(panel, label, (_LEFT + j * _CELL + _CELL // 2, _TOP - 14), 0.45, centre=True)
    for i, label in enumerate(result.labels):
        y0 = _TOP + i * _CELL
        _text(panel, label, (14, y0 + _CELL // 2 + 5), 0.45)
        for j in range(k):
            x0 = _LEFT + j * _CELL
            count = int(result.matrix[i, j])
            share = count / rows[i] if rows[i] else 0.0
            fill = tuple(int(v) for v in _LOW + share * (_HIGH - _LOW))
            cv2.rectangle(panel, (x0, y0), (x0 + _CELL - 1, y0 + _CELL - 1), fill, -1)
            cv2.rectangle(panel, (x0, y0), (x0 + _CELL - 1, y0 + _CELL - 1), (200, 200, 200), 1)
            ink = (255, 255, 255) if share > 0.5 else _INK
            _text(
                panel, str(count), (x0 + _CELL // 2, y0 + _CELL // 2 - 8), 0.6, ink, centre=True, thickness=2
            )
            if rows[i]:
                _text(
                    panel,
                    f"{100 * share:.0f}%",
                    (x0 + _CELL // 2, y0 + _CELL // 2 + 16),
                    0.4,
                    ink,
                    centre=True,
                )
    return panel


def confusion_figure(result: SurveyResult) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB: rows zoom, tilt, pan; columns perception (when present), ground truth."""
    sources = sorted(result.results, key=lambda s: (s != "perception", s != "truth", s))
    rows = [np.hstack([_panel(result.results[src][axis], src) for src in sources]) for axis in AXES]
    return np.vstack(rows)


def write_confusion_figure(result: SurveyResult, path: str | Path) -> Path:
    """Write :func:`confusion_figure` as a PNG to ``path`` (its folder must exist)."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"{path}: the plot is written as PNG; give a file name ending in .png")
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist; create it or pick another plot path")
    image = cv2.cvtColor(confusion_figure(result), cv2.COLOR_RGB2BGR)
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as err:
        raise InputError(f"{path}: cannot write the plot ({err})") from err
    if not ok:
        raise InputError(f"{path}: cannot write the plot (OpenCV refused the path)")
    return path
