"""Objects carried from frame to frame between detections: pyramidal Lucas–Kanade in both eyes.

A detector that answers in 0.5 s sees a world that has moved on. The :class:`Tracker` keeps one
:class:`Track` per detected object (a pair of stereo detections): feature points inside its mask (or box)
in each eye, followed by OpenCV's pyramidal Lucas–Kanade with a forward–backward check (a point that does
not come back to where it started within ``fb_max_px`` is dropped). The box moves with the median motion of
its points, the reference point (a grasper's jaw tip) with the median motion of the points nearest it.
An object that is not a tool keeps its points off the other objects' masks (a shaft lying across a block
would otherwise lend the block the strongest corners, which move with the shaft).

Each track carries ``detected_s``, when the detection behind it was captured, and a ``quality`` in 0 … 1,
in the eye that does worse: the share of its points that the newest frame kept (of those the frame
before had, less those lost where their predicted place is off the image: the object is partly out of
view, not lost), where that is lower than before, else rising back towards it over ``QUALITY_TAU_S``. It
says how well tracking works now: a frame that loses most of the points (the object hidden, blurred,
gone) brings it down at once, while points lost once, as a grasper's jaws open, do not count against the
track for the rest of its life (the share of the points seeded would). A track whose quality falls below
``min_quality`` (or that leaves the image) is dropped.

A new detection (of a frame that may be older than the newest one: detection is slow) is first carried
from its own frame to the newest, then associated with the tracks of its class by a minimum-cost
assignment (:func:`scipy.optimize.linear_sum_assignment`) on box overlap and centre distance, so an
object keeps its identity (``track_id``) through a crossing; the detections left over start new tracks,
the tracks left over keep being tracked until their quality falls, or until a second detection in a
row does not find them. A dropped track's id is kept for
``lost_s``: a detection of its class near where it was lost takes it back.

A left-eye detection that no right-eye one pairs with (the stereo matcher found nothing: a thin shaft,
an object cut by the border; or the right eye's detector missed it) still counts: it confirms the track
of its class it falls on, whose right eye is then carried by tracking alone, and where it is cut by the
image border and no track is there it starts a **one-eye track** (``right`` None), so that an object
leaving the view stays in the loop's sight between detections (the loop places it at the border,
docs/closed-loop.md). A stereo track whose right eye is lost while its left eye holds (a zoom step on a
large object at the border) goes on as a one-eye track; a paired detection later gives a one-eye track
its right eye.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from ravencam.config.settings import Settings
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.geometry.pairing import pair_stereo
from ravencam.perception.stereo_match import RIM_PX, detection_mask

__all__ = [
    "CameraMotion",
    "Track",
    "Tracker",
    "box_iou",
    "camera_motion",
    "camera_shift_px",
    "flow_points",
    "image_shift_px",
]

LK_WINDOW = (15, 15)  # larger windows take in the still background around thin instruments
LK_LEVELS = 3
GUESSED_LEVELS = 1
LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
NEAR_POINT = 8  # the reference point moves with this many of its nearest tracked points
# an object's points keep this far (px) from the masks of the other objects of its frame (their rim,
# as its own mask is grown by RIM_PX): a corner on another object's edge moves with that object
OTHERS_CLEAR_PX = RIM_PX
QUALITY_TAU_S = 0.2  # after a frame that lost points, quality climbs back over this long, s
SHIFT_SCALE = 4  # the whole image's shift is measured at 1/4 size (1.3 ms an eye at 1280 × 720)
SHIFT_MIN_PX = 2.0  # a smaller whole-image shift is taken as none: a still camera tracks as before
SHIFT_MIN_RESPONSE = 0.2  # phase correlation's peak below this: no clear shift of the whole image
ZOOM_BELOW = 0.5  # a weaker peak of the shift alone: the view may have zoomed, so scales are tried
ZOOM_SCALES = tuple(1.0 + 0.02 * k for k in range(-5, 6) if k)  # a zoom step scales the view ~3 %
ZOOM_FINE = 0.01  # then the scales this far either side of the best


def _gray(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb


def flow_points(
    prev_gray: np.ndarray,
    next_gray: np.ndarray,
    points_px: np.ndarray,
    fb_max_px: float = 1.0,
    guess_shift_px: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(K, 2)`` px of ``prev_gray`` followed into ``next_gray`` by pyramidal Lucas–Kanade,
    forward and back, starting from ``guess_shift_px`` ``(2,)`` (the motion a track predicts): returns the
    new points ``(K, 2)`` px and ``(K,)`` bool, True where the point was found both ways and came back
    within ``fb_max_px`` of where it started."""
    if len(points_px) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    p0 = np.ascontiguousarray(points_px, np.float32).reshape(-1, 1, 2)
    kw = {"winSize": LK_WINDOW, "maxLevel": LK_LEVELS, "criteria": LK_CRITERIA}
    if guess_shift_px is not None and np.any(guess_shift_px):
        guess = (p0 + np.asarray(guess_shift_px, np.float32).reshape(1, 1, 2)).astype(np.float32)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(
            prev_gray, next_gray, p0, guess, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw
        )
    else:
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev_gray, next_gray, p0, None, **kw)
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(next_gray, prev_gray, p1, None, **kw)
    fb = np.linalg.norm((p0 - p0b).reshape(-1, 2), axis=1)
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb <= fb_max_px)
    return p1.reshape(-1, 2), ok


@functools.lru_cache(maxsize=4)
def _hanning(width: int, height: int) -> np.ndarray:
    return cv2.createHanningWindow((width, height), cv2.CV_32F)


def image_shift_px(prev_gray: np.ndarray, next_gray: np.ndarray) -> tuple[np.ndarray, float]:
    """How far the whole image moved from ``prev_gray`` to ``next_gray`` (``(H, W)`` uint8): ``(2,)`` px
    and the phase correlation's peak response (0 … 1, how clearly one shift explains the pair).

    The camera's own motion: one step of the arm's tilt moves the view some 45 px at once, more than
    Lucas–Kanade's pyramid follows on a thin instrument; the floor, which fills most of the view,
    moves by it. Measured by :func:`cv2.phaseCorrelate` on 1/:data:`SHIFT_SCALE` size images."""
    return _small_shift(_small(prev_gray), _small(next_gray), prev_gray.shape)


def _small(gray: np.ndarray) -> np.ndarray:
    h, w = gray.shape
    size = (max(8, w // SHIFT_SCALE), max(8, h // SHIFT_SCALE))
    return cv2.resize(gray, size, interpolation=cv2.INTER_AREA).astype(np.float32)


def _small_shift(a: np.ndarray, b: np.ndarray, full_shape: tuple[int, ...]) -> tuple[np.ndarray, float]:
    (dx, dy), response = cv2.phaseCorrelate(a, b, _hanning(a.shape[1], a.shape[0]))
    return np.array([dx * full_shape[1] / a.shape[1], dy * full_shape[0] / a.shape[0]]), float(response)


def _clear(shift: np.ndarray, response: float) -> np.ndarray:
    if response < SHIFT_MIN_RESPONSE or np.hypot(*shift) < SHIFT_MIN_PX:
        return np.zeros(2)
    return shift


def camera_shift_px(prev_gray: np.ndarray, next_gray: np.ndarray) -> np.ndarray:
    """:func:`image_shift_px` where it is clear and at least :data:`SHIFT_MIN_PX`, else zero: ``(2,)`` px."""
    return _clear(*image_shift_px(prev_gray, next_gray))


@dataclass(frozen=True)
class CameraMotion:
    """The whole view's motion from one frame to the next, a zoom about ``centre_px`` and a shift: a
    point ``p`` moves to ``centre_px + scale · (p − centre_px) + shift_px`` (px)."""

    shift_px: np.ndarray = field(default_factory=lambda: np.zeros(2))
    scale: float = 1.0
    centre_px: tuple[float, float] = (0.0, 0.0)

    def at(self, points_px: np.ndarray) -> np.ndarray:
        """How far the view moves points ``(N, 2)`` px: ``(N, 2)`` px."""
        p = np.asarray(points_px, float).reshape(-1, 2)
        return self.shift_px + (self.scale - 1.0) * (p - np.asarray(self.centre_px))


def camera_motion(prev_gray: np.ndarray, next_gray: np.ndarray) -> CameraMotion:
    """The camera's own motion from ``prev_gray`` to ``next_gray`` (``(H, W)`` uint8): the whole image's
    shift (:func:`camera_shift_px`), or, where no shift alone explains the pair clearly (peak response
    below :data:`ZOOM_BELOW`), the zoom of :data:`ZOOM_SCALES` about the centre and shift that do best.

    A zoom step of the arm scales the view by about 3 % (at the demo's working distance); two in one
    command give the shift alone a weak peak, at a shift that is no motion at all (72 px for two
    zoom-out steps at the demo's start), from which Lucas–Kanade lost every track. Scales are tried
    2 % apart over ±10 %, then 1 % either side of the best (about 8 ms an eye, on such frames only)."""
    return _small_motion(_small(prev_gray), _small(next_gray), prev_gray.shape)


def _small_motion(a: np.ndarray, b: np.ndarray, full_shape: tuple[int, ...]) -> CameraMotion:
    height, width = full_shape[:2]
    shift, response = _small_shift(a, b, full_shape)
    scale = 1.0
    if response < ZOOM_BELOW:
        h, w = a.shape
        window = _hanning(w, h)

        def tried(s: float) -> tuple[float, np.ndarray, float]:
            m = np.float32([[s, 0, (1 - s) * w / 2], [0, s, (1 - s) * h / 2]])
            zoomed = cv2.warpAffine(a, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            (dx, dy), r = cv2.phaseCorrelate(zoomed, b, window)
            return r, np.array([dx * width / w, dy * height / h]), s

        def peak(t: tuple[float, np.ndarray, float]) -> float:
            return t[0] if np.isfinite(t[0]) else -1.0  # a blank view has no peak

        best = max((tried(s) for s in ZOOM_SCALES), key=peak)
        best = max([best, tried(best[2] - ZOOM_FINE), tried(best[2] + ZOOM_FINE)], key=peak)
        if peak(best) > response:
            response, shift, scale = best
    if scale == 1.0:
        shift = _clear(shift, response)
    elif response < SHIFT_MIN_RESPONSE:
        shift, scale = np.zeros(2), 1.0
    return CameraMotion(shift, scale, (width / 2, height / 2))


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of boxes ``a`` ``(N, 4)`` and ``b`` ``(M, 4)`` (x0, y0, x1, y1): ``(N, M)``."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


@dataclass
class _EyeTrack:
    """One eye of a track: the detection as carried (its box unclipped), its points, and how well the
    recent frames kept them (``kept``, smoothed over ``QUALITY_TAU_S``)."""

    det: Detection
    points: np.ndarray  # (K, 2) px
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))  # px/s of its points, smoothed
    kept: float = 1.0

    @property
    def quality(self) -> float:
        """How far the track is to be trusted now, 0 … 1 (see the module doc)."""
        return self.kept

    def moved(
        self,
        new_points: np.ndarray,
        ok: np.ndarray,
        dt_s: float,
        camera_px: np.ndarray | None = None,
        left_view: int = 0,
    ) -> _EyeTrack:
        """The track after its points moved to ``new_points`` (those with ``ok``) in ``dt_s``, while the
        whole image moved by ``camera_px`` ``(2,)`` (the camera's motion, which its velocity leaves out);
        ``left_view`` of the points lost were carried out of the image (they do not count against it)."""
        old, new = self.points[ok], new_points[ok].astype(np.float32)
        # what this frame kept of what the last one had and could still show
        share = len(new) / max(1, len(self.points) - left_view)
        a = 1.0 - np.exp(-max(dt_s, 0.0) / QUALITY_TAU_S)
        # a loss counts at once; trust comes back slowly
        kept = float(min(share, (1.0 - a) * self.kept + a * share))
        if len(new) == 0:
            return _EyeTrack(self.det, new.reshape(0, 2), self.velocity, 0.0)
        shift = np.median(new - old, axis=0)
        velocity = self.velocity
        own = shift if camera_px is None else shift - camera_px  # a jump of the camera is not the object's
        if dt_s > 0:
            velocity = 0.5 * velocity + 0.5 * own / dt_s if np.any(velocity) else own / dt_s
        x0, y0, x1, y1 = self.det.box
        box = (x0 + shift[0], y0 + shift[1], x1 + shift[0], y1 + shift[1])
        point = self.det.point
        if point is not None:  # the reference point moves with the points nearest it
            near = np.argsort(np.linalg.norm(old - np.asarray(point), axis=1))[:NEAR_POINT]
            d = np.median(new[near] - old[near], axis=0)
            point = (float(point[0] + d[0]), float(point[1] + d[1]))
        det = replace(
            self.det, box=tuple(float(v) for v in box), point=point, mask=None
        )  # the mask stays behind
        return _EyeTrack(det, new, velocity, kept)


@dataclass
class Track:
    """One object carried between detections.

    ``track_id`` stays the same for the object's life; ``left``/``right`` its detection in each eye as
    carried to the newest frame (box clipped to the image; ``right`` None for a one-eye track, see the
    module doc); ``detected_s`` the capture time of the frame
    its last detection was made on; ``quality`` 0 … 1 (see the module doc); ``t_s`` the newest frame's
    time.
    """

    track_id: int
    label: str
    left: Detection
    right: Detection | None
    detected_s: float
    quality: float
    t_s: float
    misses: int = 0  # detections since its last one that did not find it

    @property
    def age_s(self) -> float:
        """Time since the detection behind it, at the newest frame, s."""
        return self.t_s - self.detected_s


def _flow_many(
    prev: np.ndarray,
    nxt: np.ndarray,
    eyes: Sequence[_EyeTrack],
    dt_s: float,
    fb_max_px: float,
    camera: CameraMotion | None = None,
) -> list[_EyeTrack]:
    """All ``eyes`` (tracks of one eye) moved from ``prev`` to ``nxt``, each point from its track's
    predicted motion plus the camera's (``camera``, the whole view's motion), by Lucas–Kanade on a crop
    around its points (the pyramids of a crop cost a fraction of the whole image's)."""
    height, width = prev.shape
    out = []
    for e in eyes:
        if len(e.points) == 0:
            out.append(e.moved(e.points, np.zeros(0, bool), dt_s))
            continue
        by_camera = camera.at(e.points) if camera is not None else np.zeros_like(e.points, float)
        shift = (e.velocity * dt_s + by_camera).astype(np.float32)  # (K, 2) px
        levels = GUESSED_LEVELS if np.any(shift) else LK_LEVELS
        margin = LK_WINDOW[0] * 2**levels + 8  # the window at the coarsest level, and some
        lo = np.minimum(e.points.min(axis=0), (e.points + shift).min(axis=0)) - margin
        hi = np.maximum(e.points.max(axis=0), (e.points + shift).max(axis=0)) + margin
        x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
        x1, y1 = min(width, int(hi[0]) + 1), min(height, int(hi[1]) + 1)
        offset = np.array([x0, y0], np.float32)
        new, ok = _flow_guess(
            np.ascontiguousarray(prev[y0:y1, x0:x1]),
            np.ascontiguousarray(nxt[y0:y1, x0:x1]),
            e.points - offset,
            shift,
            fb_max_px,
            levels,
        )
        # a lost point whose predicted place is off the image left the view: the object is partly out
        # (the track is dropped when most of it is), not lost by the tracker
        ahead = e.points + shift
        off = (ahead[:, 0] < 0) | (ahead[:, 1] < 0) | (ahead[:, 0] >= width) | (ahead[:, 1] >= height)
        moved = e.moved(
            new + offset,
            ok,
            dt_s,
            np.median(by_camera[ok] if ok.any() else by_camera, axis=0),
            int(np.count_nonzero(off & ~ok)),
        )
        out.append(replace(moved, det=_pinned(moved.det, e.det.box, width, height)))
    return out


def _pinned(det: Detection, before: Sequence[float], width: int, height: int) -> Detection:
    """``det`` with each side of its box that lay on the image border (``before``, the box a frame ago,
    within :meth:`~ravencam.geometry.detections.Detection.touches_border`'s 1 px) kept there: the object
    is cut by the border, and as it moves in (or the camera zooms out) more of it comes into view, so
    that side does not move in with the points."""
    x0, y0, x1, y1 = det.box
    if before[0] <= 1.0:
        x0 = min(x0, 0.0)
    if before[1] <= 1.0:
        y0 = min(y0, 0.0)
    if before[2] >= width - 1.0:
        x1 = max(x1, float(width))
    if before[3] >= height - 1.0:
        y1 = max(y1, float(height))
    box = (x0, y0, x1, y1)
    return det if box == tuple(det.box) else replace(det, box=box)


def _flow_guess(prev, nxt, pts, guess, fb_max_px, levels):
    """:func:`flow_points` from a predicted shift per point; with a prediction, two pyramid levels do
    (the coarse levels, where a thin instrument is lost in the still background, are what it replaces)."""
    p0 = np.ascontiguousarray(pts, np.float32).reshape(-1, 1, 2)
    kw = {"winSize": LK_WINDOW, "maxLevel": levels, "criteria": LK_CRITERIA}
    p1 = (p0 + guess.astype(np.float32).reshape(-1, 1, 2)).astype(np.float32)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, p0, p1, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(nxt, prev, p1, p0.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    fb = np.linalg.norm((p0 - p0b).reshape(-1, 2), axis=1)
    return p1.reshape(-1, 2), (st1.ravel() == 1) & (st2.ravel() == 1) & (fb <= fb_max_px)


def _clipped(det: Detection, width: int, height: int) -> Detection:
    x0, y0, x1, y1 = det.box
    return replace(det, box=(max(0.0, x0), max(0.0, y0), min(float(width), x1), min(float(height), y1)))


def _covers(a: Sequence[float], b: Sequence[float], share: float = 0.5) -> bool:
    """Whether box ``a`` covers at least ``share`` of box ``b`` (``x0, y0, x1, y1`` px)."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    area = (b[2] - b[0]) * (b[3] - b[1])
    return iw > 0 and ih > 0 and area > 0 and iw * ih >= share * area


def _inside(det: Detection, width: int, height: int) -> bool:
    """Enough of the box inside the image to be followed (a third of its width and height)."""
    x0, y0, x1, y1 = det.box
    w, h = x1 - x0, y1 - y0
    return min(x1, width) - max(x0, 0) >= w / 3 and min(y1, height) - max(y0, 0) >= h / 3


class Tracker:
    """Tracks of the objects of a stereo stream (see the module doc); :meth:`update` once per frame.

    Args:
        settings: camera, classes, pairing, and ``perception.track_min_quality``.
        max_points: feature points seeded per object and eye.
        fb_max_px: forward–backward error up to which a point is kept.
        max_centre_px: a detection farther than this from a track (box centres) is not its.
        history_s: how far back a detection's frame may lie (its points are carried through the frames
            since, one by one).
        max_misses: a track that this many detections in a row (made after its own) did not find, and
            one more, is dropped (the detector's word wins over a track that drifted or never was).
        lost_s: a dropped track's id is given back to a detection of its class near where it was lost
            within this long (a grasper whose points were lost as its jaws closed stays the same object).
        camera_motion: measure the camera's own motion between frames (:func:`camera_motion`) and
            start every track's Lucas–Kanade from it (off: each track's own predicted motion only).
    """

    def __init__(
        self,
        settings: Settings,
        *,
        max_points: int = 40,
        fb_max_px: float = 1.0,
        max_centre_px: float = 120.0,
        history_s: float = 5.0,
        lost_s: float = 2.0,
        max_misses: int = 1,
        camera_motion: bool = True,
    ) -> None:
        self.settings = settings
        self.min_quality = settings.perception.track_min_quality
        self.max_points, self.fb_max_px, self.max_centre_px = max_points, fb_max_px, max_centre_px
        self.history_s, self.lost_s, self.max_misses = history_s, lost_s, max_misses
        self.camera_motion = camera_motion
        self._tools = frozenset(settings.classes.members("grasper"))
        self._small: tuple[np.ndarray, np.ndarray] | None = None  # the last frame's eyes, 1/SHIFT_SCALE size
        self.tracks: list[Track] = []
        self._eyes: dict[int, tuple[_EyeTrack, _EyeTrack | None]] = {}
        # (t_s, left gray, right gray, and per eye the whole image's shift from the frame before, px)
        self._frames: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._lost: list[tuple[Track, float]] = []  # dropped tracks and when, kept lost_s for their ids
        self._next_id = 1

    # -- public ----------------------------------------------------------------------------------

    def update(
        self,
        left_rgb: np.ndarray,
        right_rgb: np.ndarray,
        t_s: float,
        detections: StereoDetections | None = None,
        *,
        detected_s: float | None = None,
    ) -> StereoDetections:
        """Carry the tracks into this frame (``(H, W, 3)`` uint8 RGB, captured at ``t_s``), then take in
        ``detections`` if there are new ones: of this frame, or of the earlier frame captured at
        ``detected_s`` (one this tracker was given; an older one than ``history_s`` is ignored). Returns
        the tracked objects as detections, left[i] and right[i] the same object, each with ``age_s`` and
        ``quality``, then the one-eye tracks' left detections (more left than right ones)."""
        gray = (_gray(left_rgb), _gray(right_rgb))
        if self._frames and self._frames[-1][1].shape != gray[0].shape:
            self.reset()
        none = CameraMotion()
        small = (_small(gray[0]), _small(gray[1])) if self.camera_motion else None
        if self._frames:
            prev = self._frames[-1]
            # the camera's own motion since the last frame, per eye (the small images kept from the last)
            measured = (
                small is not None and self._small is not None and self._small[0].shape == small[0].shape
            )
            motions = (
                tuple(_small_motion(a, b, gray[0].shape) for a, b in zip(self._small, small))
                if measured
                else (none, none)
            )
            now = (t_s, *gray, *motions)
            self._carry(prev, now)
        else:
            now = (t_s, *gray, none, none)
        self._frames.append(now)
        self._small = small
        while self._frames and self._frames[0][0] < t_s - self.history_s:
            self._frames.pop(0)
        for track in self.tracks:
            track.t_s = t_s
        if detections is not None:
            self._take(detections, t_s if detected_s is None else detected_s, t_s)
        self.tracks.sort(key=lambda t: t.right is None)  # stable: the one-eye tracks last
        return self.detections()

    def detections(self) -> StereoDetections:
        """The tracked objects as stereo detections (left[i] and right[i] are track i), the one-eye
        tracks' left detections after them (:meth:`update` keeps them last)."""
        left, right = [], []
        for t in self.tracks:
            left.append(replace(t.left, age_s=t.age_s, quality=t.quality))
            if t.right is not None:
                right.append(replace(t.right, age_s=t.age_s, quality=t.quality))
        return StereoDetections(tuple(left), tuple(right))

    def reset(self) -> None:
        """Forget every track and frame (a new scene, a jump of the camera)."""
        self.tracks.clear()
        self._eyes.clear()
        self._frames.clear()
        self._lost.clear()
        self._small = None

    # -- pieces ----------------------------------------------------------------------------------

    def _seed(
        self,
        gray: np.ndarray,
        det: Detection,
        mask: np.ndarray | None = None,
        others: Sequence[np.ndarray] = (),
    ) -> np.ndarray:
        """Good features to track inside the detection's ``mask`` ``(H, W)`` bool (grown a little: its
        silhouette's edge moves with it; None: the detection's own, decoded) or the inner part of its
        box; more near its reference point, which is what is triangulated. An object that is not a tool
        keeps ``OTHERS_CLEAR_PX`` from ``others``, the masks ``(H, W)`` bool of the other objects of its
        frame: where a shaft lies across a block, the corners on the shaft's edge are the strongest in
        the block's rim, and they move with the shaft (a tool keeps them: its jaws hold what it carries,
        which moves with them). Worked out on the box's crop: a whole-image search costs ten times as
        much."""
        height, width = gray.shape
        pad = RIM_PX + 3
        x0, y0, x1, y1 = (round(v) for v in det.box)
        x0, y0, x1, y1 = max(0, x0 - pad), max(0, y0 - pad), min(width, x1 + pad), min(height, y1 + pad)
        if x1 - x0 < 2 * pad + 2 or y1 - y0 < 2 * pad + 2:
            return np.zeros((0, 2), np.float32)
        crop = np.ascontiguousarray(gray[y0:y1, x0:x1])
        if mask is None:
            mask = detection_mask(det, height, width)
        if mask is not None:
            k = 2 * RIM_PX + 1
            region = cv2.dilate(mask[y0:y1, x0:x1].astype(np.uint8), np.ones((k, k), np.uint8))
            if others and det.label not in self._tools:
                near = np.logical_or.reduce([o[y0:y1, x0:x1] for o in others]).astype(np.uint8)
                k = 2 * OTHERS_CLEAR_PX + 1
                region[cv2.dilate(near, np.ones((k, k), np.uint8)) > 0] = 0
        else:  # without a mask, keep off the box's border, where the background shows
            region = np.zeros(crop.shape, np.uint8)
            h, w = crop.shape
            mx, my = pad + (w - 2 * pad) // 8, pad + (h - 2 * pad) // 8
            region[my : h - my, mx : w - mx] = 1
        pts = cv2.goodFeaturesToTrack(crop, self.max_points, 0.01, 4, mask=region, blockSize=5)
        pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2)
        if det.point is not None:
            px, py = round(det.point[0]) - x0, round(det.point[1]) - y0
            near = np.zeros_like(region)
            near[max(0, py - 40) : max(0, py + 40), max(0, px - 40) : max(0, px + 40)] = 1
            near &= region
            if near.any():
                extra = cv2.goodFeaturesToTrack(crop, self.max_points // 2, 0.01, 3, mask=near, blockSize=5)
                if extra is not None:
                    pts = np.concatenate([pts, extra.reshape(-1, 2)])
        return (pts + np.array([x0, y0], np.float32)).astype(np.float32)

    def _carry(self, prev, now) -> None:
        """Every track from frame ``prev`` into frame ``now`` (``(t_s, left, right, motion left, motion
        right)``); drop those whose left eye cannot be followed (:meth:`_holds`); one whose right eye
        alone cannot goes on in the left eye."""
        dt = now[0] - prev[0]
        ids = [t.track_id for t in self.tracks]
        two = [i for i in ids if self._eyes[i][1] is not None]
        left = _flow_many(prev[1], now[1], [self._eyes[i][0] for i in ids], dt, self.fb_max_px, now[3])
        moved = _flow_many(prev[2], now[2], [self._eyes[i][1] for i in two], dt, self.fb_max_px, now[4])
        right = dict(zip(two, moved))
        height, width = now[1].shape
        kept = []
        for track, el in zip(self.tracks, left):
            er = right.get(track.track_id)
            if not self._holds(el, width, height):
                del self._eyes[track.track_id]
                if er is not None:  # a one-eye track has no right eye to come back with
                    self._lost.append((track, now[0]))  # its id comes back if it is detected again soon
                continue
            if er is not None and not self._holds(er, width, height):
                er = None  # the left eye holds: it goes on as a one-eye track (a paired detection mends it)
            quality = el.quality if er is None else min(el.quality, er.quality)
            self._eyes[track.track_id] = (el, er)
            track.left = _clipped(el.det, width, height)
            track.right = None if er is None else _clipped(er.det, width, height)
            track.quality = quality
            kept.append(track)
        self.tracks = kept
        self._lost = [(t, when) for t, when in self._lost if now[0] - when <= self.lost_s]

    def _holds(self, eye: _EyeTrack, width: int, height: int) -> bool:
        """Whether one eye of a track can still be followed: quality at least ``min_quality``, three
        points, a third of its box in the image."""
        return eye.quality >= self.min_quality and len(eye.points) >= 3 and _inside(eye.det, width, height)

    def _take(self, detections: StereoDetections, detected_s: float, t_s: float) -> None:
        """Pair the new detections, carry them from their frame through the frames since to this one,
        and associate them with the tracks of their class; then the left-eye detections left unpaired
        (see the module doc)."""
        start = next((k for k, f in enumerate(self._frames) if f[0] == detected_s), None)
        if start is None:  # a frame this tracker never saw, or one too old
            return
        cfg = self.settings
        paired = pair_stereo(detections.left, detections.right, cfg.camera, cfg.classes, cfg.pairing)
        frame = self._frames[start]
        height, width = frame[1].shape
        masks = {
            eye: [detection_mask(d, height, width) for d in dets]
            for eye, dets in ((1, detections.left), (2, detections.right))
        }

        def seeded(eye: int, k: int, det: Detection) -> _EyeTrack:
            others = [m for i, m in enumerate(masks[eye]) if i != k and m is not None]
            return _EyeTrack(det, self._seed(frame[eye], det, masks[eye][k], others))

        fresh_l, fresh_r = [], []
        for p in paired.pairs:
            fresh_l.append(seeded(1, p.left, replace(detections.left[p.left], label=p.label)))
            fresh_r.append(seeded(2, p.right, replace(detections.right[p.right], label=p.label)))
        single = [
            seeded(1, u.index, replace(detections.left[u.index], label=u.label))
            for u in paired.unmatched
            if u.eye == "left"
        ]
        for prev, now in zip(self._frames[start:], self._frames[start + 1 :]):
            dt = now[0] - prev[0]
            fresh_l = _flow_many(prev[1], now[1], fresh_l, dt, self.fb_max_px, now[3])
            fresh_r = _flow_many(prev[2], now[2], fresh_r, dt, self.fb_max_px, now[4])
            single = _flow_many(prev[1], now[1], single, dt, self.fb_max_px, now[3])
        height, width = self._frames[-1][1].shape
        fresh = [
            (el, er, min(el.quality, er.quality))
            for el, er in zip(fresh_l, fresh_r)
            if len(el.points) >= 3 and len(er.points) >= 3 and min(el.quality, er.quality) >= self.min_quality
        ]
        before = list(self.tracks)
        confirmed: set[int] = set()
        for label in sorted({f[0].det.label for f in fresh}):
            idx = [i for i, f in enumerate(fresh) if f[0].det.label == label]
            cand = [t for t in self.tracks if t.label == label]
            lost = [t for t, _ in self._lost if t.label == label]
            assigned = {}
            for a, b in self._associate([fresh[i][0].det for i in idx], cand):
                assigned[a] = cand[b]
            rest = [a for a in range(len(idx)) if a not in assigned]
            for a, b in self._associate(
                [fresh[idx[r]][0].det for r in rest], lost
            ):  # a dropped track is back
                track = lost[b]
                assigned[rest[a]] = track
                self._lost = [(t, w) for t, w in self._lost if t is not track]
                self.tracks.append(track)
                self._eyes[track.track_id] = fresh[idx[rest[a]]][:2]
            for a, i in enumerate(idx):
                el, er, quality = fresh[i]
                track = assigned.get(a)
                if track is None:
                    track = Track(self._next_id, label, el.det, er.det, detected_s, quality, t_s)
                    self._next_id += 1
                    self.tracks.append(track)
                else:
                    track.detected_s = detected_s
                    old_l, old_r = self._eyes[track.track_id]
                    el.velocity = old_l.velocity  # the track knows how it moves
                    er.velocity = old_r.velocity if old_r is not None else old_l.velocity
                track.left, track.right = _clipped(el.det, width, height), _clipped(er.det, width, height)
                track.quality = 1.0 if detected_s == t_s else quality
                track.misses = 0
                confirmed.add(track.track_id)
                self._eyes[track.track_id] = (el, er)
        self._take_single(single, confirmed, detected_s, t_s)
        for track in before:  # not found by this detection: once may be the detector, twice is the track
            if track.track_id not in confirmed:
                track.misses += 1
                if track.misses > self.max_misses:
                    self.tracks.remove(track)
                    del self._eyes[track.track_id]

    def _take_single(
        self, single: Sequence[_EyeTrack], confirmed: set[int], detected_s: float, t_s: float
    ) -> None:
        """The unpaired left-eye detections (carried to the newest frame): each confirms the track of
        its class it falls on that no paired detection confirmed (its right eye goes on by tracking),
        or, cut by the image border, starts a one-eye track; one on an object that a paired detection
        already stands for (a second detection of it) is left."""
        height, width = self._frames[-1][1].shape
        single = [e for e in single if len(e.points) >= 3 and e.quality >= self.min_quality]
        for label in sorted({e.det.label for e in single}):
            mine = [e for e in single if e.det.label == label]
            cand = [t for t in self.tracks if t.label == label and t.track_id not in confirmed]
            taken = set()
            for a, b in self._associate([e.det for e in mine], cand):
                el, track = mine[a], cand[b]
                taken.add(a)
                old_l, old_r = self._eyes[track.track_id]
                el.velocity = old_l.velocity
                track.detected_s, track.misses = detected_s, 0
                track.left = _clipped(el.det, width, height)
                quality = el.quality if old_r is None else min(el.quality, old_r.quality)
                track.quality = 1.0 if detected_s == t_s and old_r is None else quality
                confirmed.add(track.track_id)
                self._eyes[track.track_id] = (el, old_r)
            for a, el in enumerate(mine):
                if a in taken or not el.det.touches_border(width, height):
                    continue
                if any(
                    _covers(t.left.box, el.det.box) for t in self.tracks if t.label == label
                ):  # the same object, detected twice
                    continue
                quality = 1.0 if detected_s == t_s else el.quality
                track = Track(self._next_id, label, el.det, None, detected_s, quality, t_s)
                self._next_id += 1
                self.tracks.append(track)
                confirmed.add(track.track_id)
                self._eyes[track.track_id] = (el, None)

    def _associate(self, dets: Sequence[Detection], tracks: Sequence[Track]) -> list[tuple[int, int]]:
        """Minimum-cost assignment of detections to tracks of one class: cost 1 − IoU plus the centre
        distance over ``max_centre_px``; a pair with no overlap and centres farther apart than
        ``max_centre_px`` is not made."""
        if not dets or not tracks:
            return []
        db = np.array([d.box for d in dets])
        tb = np.array([t.left.box for t in tracks])
        iou = box_iou(db, tb)
        dc = 0.5 * (db[:, None, :2] + db[:, None, 2:]) - 0.5 * (tb[None, :, :2] + tb[None, :, 2:])
        dist = np.linalg.norm(dc, axis=2)
        gate = (iou > 0) | (dist < self.max_centre_px)
        cost = np.where(gate, (1.0 - iou) + dist / self.max_centre_px, 1e6)
        rows, cols = linear_sum_assignment(cost)
        return [(int(r), int(c)) for r, c in zip(rows, cols) if gate[r, c]]
