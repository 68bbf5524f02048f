"""The paper's survey evaluation of the control rules (its Fig. 5), on ravencam's own pipeline.

Raters look at stereo pairs and choose, per axis, how the camera should move; the majority per axis is
the desired command (:func:`~ravencam.evaluation.agreement.majority`; ties documented there). The
pipeline proposes a move for each pair, from ground-truth detections (what perfect perception would
give) and from perception; confusion matrices (rows desired, columns proposed), agreement and Cohen's
kappa per axis compare the two. Formats: docs/formats.md, "Survey votes".
"""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, get_args

import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.config.classes import DEFAULT_CLASSES, ClassList
from ravencam.config.settings import Settings
from ravencam.control.proposal import Pan, Proposal, Tilt, Zoom
from ravencam.errors import InputError
from ravencam.evaluation.agreement import (
    cohen_kappa,
    confusion_matrix,
    fleiss_kappa,
    majority,
    observed_agreement,
)
from ravencam.formats import parse_detections, parse_pose, read_json
from ravencam.geometry.detections import StereoDetections
from ravencam.geometry.pose import CameraPose

__all__ = [
    "AXES",
    "VOTE_COLUMNS",
    "Vote",
    "DesiredMove",
    "TruthPair",
    "AxisResult",
    "SurveyResult",
    "parse_votes",
    "load_votes",
    "desired_moves",
    "load_truth_set",
    "check_voted_pairs",
    "load_detection_folder",
    "detect_pairs",
    "propose_pairs",
    "evaluate_survey",
    "format_share",
]

# Each axis's choices in the order of the matrices' rows and columns (the proposal's own types).
AXES: dict[str, tuple[str, ...]] = {"zoom": get_args(Zoom), "tilt": get_args(Tilt), "pan": get_args(Pan)}
VOTE_COLUMNS = ("pair_id", "rater", "zoom", "tilt", "pan")


@dataclass(frozen=True)
class Vote:
    """One rater's choice for one pair (``line``: where it stands in the votes file)."""

    pair_id: int
    rater: str
    zoom: str
    tilt: str
    pan: str
    line: int = 0

    def choice(self, axis: str) -> str:
        return getattr(self, axis)


@dataclass(frozen=True)
class DesiredMove:
    """The raters' verdict on one pair: per axis the votes per choice and the majority (None: a tie
    between two moves, so the pair is left out of that axis)."""

    pair_id: int
    counts: Mapping[str, Mapping[str, int]]
    desired: Mapping[str, str | None]

    @property
    def raters(self) -> int:
        return sum(self.counts["zoom"].values())


@dataclass(frozen=True)
class TruthPair:
    """One pair of a synth dataset: its images, camera, pose and ground-truth detections."""

    pair_id: int
    left_image: Path
    right_image: Path
    camera: StereoCamera | None
    pose: CameraPose
    detections: StereoDetections


@dataclass(frozen=True)
class AxisResult:
    """One axis of one proposal source: ``matrix`` ``(K, K)`` counts, rows desired, columns proposed."""

    axis: str
    labels: tuple[str, ...]
    matrix: np.ndarray
    agreement: float | None
    kappa: float | None
    excluded_ties: int

    @property
    def pairs(self) -> int:
        return int(self.matrix.sum())

    def to_json(self) -> dict[str, Any]:
        return {
            "labels": list(self.labels),
            "rows_desired_cols_proposed": self.matrix.tolist(),
            "pairs": self.pairs,
            "excluded_ties": self.excluded_ties,
            "agreement": self.agreement,
            "kappa": self.kappa,
        }


@dataclass(frozen=True)
class SurveyResult:
    """Everything of one survey evaluation. ``results[source][axis]``; sources ``truth``, ``perception``."""

    desired: Mapping[int, DesiredMove]
    proposals: Mapping[str, Mapping[int, Proposal]]
    results: Mapping[str, Mapping[str, AxisResult]]
    inter_rater_kappa: Mapping[str, float | None]
    raters: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        pairs = []
        for pid, move in self.desired.items():
            pairs.append(
                {
                    "pair_id": pid,
                    "votes": {axis: dict(move.counts[axis]) for axis in AXES},
                    "desired": dict(move.desired),
                    "proposed": {
                        src: {axis: getattr(props[pid], axis) for axis in AXES}
                        for src, props in self.proposals.items()
                    },
                }
            )
        return {
            "pairs_voted": len(self.desired),
            "raters": list(self.raters),
            "inter_rater_fleiss_kappa": dict(self.inter_rater_kappa),
            "sources": {
                src: {axis: r.to_json() for axis, r in axes.items()} for src, axes in self.results.items()
            },
            "pairs": pairs,
        }


# -- votes ----------------------------------------------------------------------------------------------


def parse_votes(text: str, source: str = "<votes>") -> tuple[Vote, ...]:
    """The votes of a CSV text with the columns of :data:`VOTE_COLUMNS` (others are ignored).

    Values are case-insensitive; ``pair_id`` is the pair's number in the truth set (leading zeros
    allowed). Every error is an InputError naming ``source``, the line and the column.
    """
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    while header is not None and not any(h.strip() for h in header):
        header = next(reader, None)
    if header is None:
        raise InputError(
            f"{source}: empty; expected a header line {','.join(VOTE_COLUMNS)} and one line per vote"
        )
    names = [h.strip().lower() for h in header]
    missing = [c for c in VOTE_COLUMNS if c not in names]
    if missing:
        raise InputError(
            f"{source}: missing column(s) {', '.join(missing)}; the header must name "
            f"{', '.join(VOTE_COLUMNS)} (it has: {', '.join(n for n in names if n) or 'nothing'})"
        )
    where = {c: names.index(c) for c in VOTE_COLUMNS}
    votes: list[Vote] = []
    first_line: dict[tuple[int, str], int] = {}
    for row in reader:
        line = reader.line_num
        if not any(cell.strip() for cell in row):
            continue
        if len(row) < len(names):
            raise InputError(f"{source}:{line}: {len(row)} field(s), the header has {len(names)}")
        cells = {c: row[k].strip() for c, k in where.items()}
        try:
            pair_id = int(cells["pair_id"])
        except ValueError:
            pair_id = -1
        if pair_id < 0:
            raise InputError(
                f"{source}:{line}: pair_id {cells['pair_id']!r} is not a pair number of the truth set "
                "(0, 1, 2, …)"
            )
        if not cells["rater"]:
            raise InputError(f"{source}:{line}: rater is empty; name who voted")
        choices = {}
        for axis, allowed in AXES.items():
            value = cells[axis].lower()
            if value not in allowed:
                shown = repr(cells[axis]) if cells[axis] else "empty"
                raise InputError(
                    f"{source}:{line}: {axis} is {shown}; allowed: {', '.join(allowed)} (none: no movement)"
                )
            choices[axis] = value
        key = (pair_id, cells["rater"])
        if key in first_line:
            raise InputError(
                f"{source}:{line}: rater {cells['rater']!r} voted on pair {pair_id} already on line "
                f"{first_line[key]}"
            )
        first_line[key] = line
        votes.append(Vote(pair_id, cells["rater"], line=line, **choices))
    if not votes:
        raise InputError(f"{source}: holds a header but no votes")
    return tuple(votes)


def load_votes(path: str | Path) -> tuple[Vote, ...]:
    from ravencam.formats import read_input

    # utf-8-sig: a spreadsheet's byte-order mark is not a column name
    return parse_votes(read_input(path, "votes file", "votes CSV file", encoding="utf-8-sig"), str(path))


def desired_moves(votes: Iterable[Vote]) -> dict[int, DesiredMove]:
    """Per pair (in pair-id order) the votes per choice and the majority per axis."""
    by_pair: dict[int, list[Vote]] = {}
    for vote in votes:
        by_pair.setdefault(vote.pair_id, []).append(vote)
    out = {}
    for pid in sorted(by_pair):
        counts, desired = {}, {}
        for axis, allowed in AXES.items():
            choices = [v.choice(axis) for v in by_pair[pid]]
            tally = Counter(choices)
            counts[axis] = {c: tally.get(c, 0) for c in allowed}
            desired[axis] = majority(choices, abstain="none")
        out[pid] = DesiredMove(pid, counts, desired)
    return out


def _inter_rater(desired: Mapping[int, DesiredMove]) -> dict[str, float | None]:
    """Fleiss' kappa per axis; None where pairs had different numbers of raters or fewer than two."""
    moves = list(desired.values())
    if not moves or len({m.raters for m in moves}) != 1 or moves[0].raters < 2:
        return {axis: None for axis in AXES}
    return {
        axis: fleiss_kappa(np.array([[m.counts[axis][c] for c in allowed] for m in moves]))
        for axis, allowed in AXES.items()
    }


# -- ground truth ---------------------------------------------------------------------------------------


def _truth_detections(entry: dict[str, Any], where: str, classes: ClassList) -> StereoDetections:
    """Perfect perception (:func:`ravencam.scene.truth_detections`): each eye's visible objects, their
    exact reference point (a block's centre, a grasper's jaw tip, projected) as the point and the visible
    mask's bounds as the box; labels checked against ``classes``."""
    from ravencam.scene.truth import truth_detections

    if not isinstance(entry.get("objects"), list):
        raise InputError(f"{where}: 'objects' must be a list of objects")
    try:
        found = truth_detections(entry, min_visible_px=0, points_inside_only=False)
    except (KeyError, TypeError) as err:
        k = _first_incomplete(entry["objects"])
        raise InputError(
            f"{where}: objects[{k}] lacks {err} (label, left/right with box and centre_px)"
        ) from None
    return parse_detections(found.to_json(), where, classes)


def _first_incomplete(objects: list[Any]) -> int:
    for k, obj in enumerate(objects):
        try:
            (
                obj["label"],
                obj["left"]["centre_px"],
                obj["right"]["centre_px"],
                obj["left"]["box"],
                obj["right"]["box"],
            )
        except (KeyError, TypeError):
            return k
    return 0


def load_truth_set(path: str | Path, classes: ClassList = DEFAULT_CLASSES) -> dict[int, TruthPair]:
    """The pairs of a ``ravencam synth`` dataset folder (or its ``truth.jsonl``), by pair id."""
    from ravencam.scene.dataset import read_truth  # the writer's own reader: one format, one parser

    path = Path(path)
    truth_file = path / "truth.jsonl" if path.is_dir() else path
    if not truth_file.is_file():
        raise InputError(
            f"{path}: no truth.jsonl there; give a dataset folder written by `ravencam synth` "
            "(or its truth.jsonl)"
            if path.exists()
            else f"{path}: truth set not found; give a dataset folder written by `ravencam synth`"
        )
    root = truth_file.parent
    out = {}
    for entry in read_truth(truth_file):
        pid = entry["pair_id"]
        where = f"{truth_file}: pair {pid}"
        if "pose" not in entry:
            raise InputError(f"{where}: missing field 'pose'")
        camera = None
        if entry.get("camera") is not None:
            try:
                camera = StereoCamera(**entry["camera"])
            except (TypeError, ValueError) as err:
                raise InputError(f"{where}: camera: {err}") from err
        out[pid] = TruthPair(
            pid,
            root / str(entry.get("left_image", f"left/{pid:06d}.png")),
            root / str(entry.get("right_image", f"right/{pid:06d}.png")),
            camera,
            parse_pose(entry["pose"], f"{where}: pose"),
            _truth_detections(entry, where, classes),
        )
    if not out:
        raise InputError(f"{truth_file}: holds no pairs")
    return out


def check_voted_pairs(
    desired: Mapping[int, DesiredMove], truth: Mapping[int, TruthPair], votes_source: str, truth_source: str
) -> None:
    """Every voted pair must be in the truth set."""
    unknown = sorted(set(desired) - set(truth))
    if unknown:
        shown = ", ".join(map(str, unknown[:8])) + (", …" if len(unknown) > 8 else "")
        raise InputError(
            f"{votes_source} has votes on pair(s) {shown} that {truth_source} does not hold "
            f"(it has pairs {min(truth)}–{max(truth)})"
        )


# -- proposals ------------------------------------------------------------------------------------------


def load_detection_folder(
    folder: str | Path,
    truth: Mapping[int, TruthPair],
    pair_ids: Iterable[int],
    classes: ClassList = DEFAULT_CLASSES,
) -> dict[int, StereoDetections]:
    """One detections JSON per pair (docs/formats.md): ``FOLDER/<left image stem>.json``, e.g.
    ``000012.json``, or ``FOLDER/<pair id>.json``, e.g. ``12.json``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(
            f"{folder}: detections folder not found; give a folder with one detections JSON per pair"
        )
    out = {}
    for pid in pair_ids:
        names = [f"{truth[pid].left_image.stem}.json", f"{pid}.json"]
        found = [folder / n for n in dict.fromkeys(names) if (folder / n).is_file()]
        if not found:
            raise InputError(
                f"{folder}: no detections for pair {pid} (expected {' or '.join(dict.fromkeys(names))})"
            )
        out[pid] = parse_detections(read_json(found[0], "detections"), str(found[0]), classes)
    return out


class PairDetector(Protocol):
    def detect_pair(self, left_bgr: np.ndarray, right_bgr: np.ndarray) -> StereoDetections: ...


def detect_pairs(
    detector: PairDetector, truth: Mapping[int, TruthPair], pair_ids: Iterable[int]
) -> dict[int, StereoDetections]:
    """Perception's detections of each pair's images (``detector``: e.g. a perception ``Detector``)."""
    from ravencam.sources.images import read_image

    out = {}
    for pid in pair_ids:
        images = []
        for path in (truth[pid].left_image, truth[pid].right_image):
            try:
                image = read_image(path)
            except InputError as err:
                raise InputError(f"{path}: cannot read the image of pair {pid}") from err
            images.append(np.ascontiguousarray(image[:, :, ::-1]))  # the detector takes OpenCV's BGR
        out[pid] = detector.detect_pair(*images)
    return out


def propose_pairs(
    detections: Mapping[int, StereoDetections], truth: Mapping[int, TruthPair], settings: Settings
) -> dict[int, Proposal]:
    """The pipeline's proposal for each pair, from the pair's pose and (when the truth set has one) its
    camera, which replaces ``settings.camera``: the pairs were made with it."""
    from ravencam.pipeline.frame import analyze_frame

    out = {}
    for pid, dets in detections.items():
        pair = truth[pid]
        pair_settings = (
            settings if pair.camera is None else settings.model_copy(update={"camera": pair.camera})
        )
        out[pid] = analyze_frame(dets, pair.pose, pair_settings).proposal
    return out


# -- the comparison -------------------------------------------------------------------------------------


def evaluate_survey(
    desired: Mapping[int, DesiredMove],
    proposals: Mapping[str, Mapping[int, Proposal]],
    raters: Iterable[str] = (),
) -> SurveyResult:
    """Confusion matrices, agreement and Cohen's kappa per source and axis over the voted pairs.

    A pair whose votes tie between two moves on an axis is left out of that axis (``excluded_ties``).
    """
    results: dict[str, dict[str, AxisResult]] = {}
    for source, props in proposals.items():
        missing = sorted(set(desired) - set(props))
        if missing:
            raise ValueError(f"source {source!r} has no proposal for pair(s) {missing}")
        results[source] = {}
        for axis, labels in AXES.items():
            kept = [pid for pid, move in desired.items() if move.desired[axis] is not None]
            matrix = confusion_matrix(
                [desired[p].desired[axis] for p in kept], [getattr(props[p], axis) for p in kept], labels
            )
            results[source][axis] = AxisResult(
                axis,
                labels,
                matrix,
                observed_agreement(matrix),
                cohen_kappa(matrix),
                len(desired) - len(kept),
            )
    return SurveyResult(desired, proposals, results, _inter_rater(desired), tuple(dict.fromkeys(raters)))


def format_share(value: float | None) -> str:
    """``74.1 %``, or ``–`` where undefined."""
    return "–" if value is None or math.isnan(value) else f"{100 * value:.1f} %"
