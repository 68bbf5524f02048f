"""One step of the closed loop: frame → detections → pairing → triangulation → proposal → policy → command.

:class:`DriveLoop` does one step per frame and returns a :class:`StepRecord` with every intermediate
and the latency of each stage, timed on the injected clock. Frames come from a camera source
(:mod:`ravencam.sources`) and detections from a perceiver (``perceive(frame) -> StereoDetections``: a
model, the renderer's truth, or an asynchronous detector with a tracker), so the same loop runs at the
bench and in tests. :func:`ravencam.pipeline.drive.run_drive` runs it over a whole source.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ravencam.config.settings import Settings
from ravencam.control.policy import CameraPolicy, Limit, Observation, PolicyDecision, within_limits
from ravencam.errors import ArmError
from ravencam.geometry.detections import StereoDetections
from ravencam.geometry.pose import CameraPose
from ravencam.moves import AXIS_OF, MOVES
from ravencam.pipeline.controls import Autonomy, LoopControls
from ravencam.pipeline.frame import FrameAnalysis, analyze_frame, camera_pose_of

if TYPE_CHECKING:
    from ravencam.sources.frames import StereoFrame

__all__ = ["StepRecord", "DriveLoop", "Autonomy", "ArmLink", "Perceive", "STAGES"]

STAGES = ("capture", "perception", "geometry", "policy", "command")
Perceive = Callable[["StereoFrame"], StereoDetections]


class ArmLink(Protocol):
    """What the loop needs of an arm driver (``ravencam.ibis.driver.ArmDriver`` has it)."""

    def state_at(self, t_s: float) -> Any: ...

    @property
    def state(self) -> Any: ...

    def send(self, proposal: Any) -> list: ...

    # optional: ``at_limit(moves) -> {letter: why}``, the moves that would clamp at a joint limit now;
    # the policy then leaves them out (``Observation.limits``) and the loop sends none of them


@dataclass
class StepRecord:
    """Everything about one step of the loop (one line of the run log).

    ``pose`` is the camera's pose, the arm's with the configured mount applied: the one triangulation
    used and the one the figures are scored with. ``arm_pose`` is the arm's own, as it reported it.
    """

    index: int
    t_s: float
    pose: CameraPose | None
    pedals: int
    autonomy: str
    detections: StereoDetections
    analysis: FrameAnalysis | None
    decision: PolicyDecision | None
    sent: str = ""
    refused: str | None = None
    latency_s: dict[str, float] = field(default_factory=dict)
    truth: Any = None
    arm: dict[str, Any] | None = None  # the arm state used: firmware time, joints, limit bits
    arm_pose: CameraPose | None = None
    in_view: list[bool] | None = None  # per true object: fully in view (simulated frames)
    _line: dict[str, Any] | None = field(default=None, repr=False, compare=False)

    @property
    def line(self) -> dict[str, Any]:
        """The run log's line of this step (:meth:`to_json`), made once."""
        if self._line is None:
            self._line = self.to_json()
        return self._line

    def to_json(self, in_view: list[bool] | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {
            "t_s": self.t_s,
            "index": self.index,
            "autonomy": self.autonomy,
            "pedals": self.pedals,
        }
        out["pose"] = self.pose.to_json() if self.pose is not None else None
        out["arm_pose"] = self.arm_pose.to_json() if self.arm_pose is not None else None
        out["arm"] = self.arm
        out["detections"] = self.detections.to_json()
        if self.analysis is not None:
            a = self.analysis.to_json()
            out.update(
                pairs=a["pairs"], unmatched=a["unmatched"], objects=a["objects"], proposal=a["proposal"]
            )
        if self.decision is not None:
            out["decision"] = {"commands": self.decision.commands, "reason": self.decision.reason}
            if self.decision.at_limit:  # wanted, but would clamp at a joint limit: shadow runs show it too
                out["decision"]["at_limit"] = self.decision.at_limit
        out["sent"] = self.sent
        out["refused"] = self.refused
        out["latency_ms"] = {k: round(v * 1000, 3) for k, v in self.latency_s.items()}
        if self.truth is not None:
            out["truth"] = {
                "objects": [
                    {"label": o.label, "position_mm": o.reference_mm.tolist()} for o in self.truth.objects
                ],
                "in_view": in_view if in_view is not None else self.in_view,
            }
        return out


def _arm_json(state: Any) -> dict[str, Any]:
    """The parts of a driver's ArmState worth a log line: its times, joints and limit bits."""
    joints = getattr(state, "joints", None)
    return {
        "t_s": state.t_s,
        "firmware_ms": state.firmware_ms,
        "limits": state.limits,
        "joints": None
        if joints is None
        else {
            "base_rad": joints.base_rad,
            "bottom_rad": joints.bottom_rad,
            "top_rad": joints.top_rad,
            "actuator_pos": joints.actuator_pos,
            "z_in": joints.z_in,
        },
    }


def _normalised_objects(
    analysis: FrameAnalysis, camera, detections: StereoDetections | None = None
) -> tuple[tuple[str, float, float], ...]:
    """Paired objects as (label, x, y) in the image, −1…1 from the centre to the edges; then the
    objects only one eye sees where their box is cut by that eye's border (the other eye, a baseline
    away, cannot see them: they are partly out of view), at the border they cross. Each object once (the
    policy counts each class's objects from frame to frame: one listed twice and then once would seem to
    have left the view): both eyes' unpaired objects of one class cut by the border are the same objects,
    by the same border or not (a grasper cut by the right border in the left eye may be cut by the top in
    the right eye), given by the eye with more of them (the left on a tie); and one that overlaps a paired
    detection of its class in its eye is that paired object."""
    out = []
    for pair in analysis.pairing.pairs:
        # the left eye sees an object furthest right, the right eye furthest left: keep the extreme
        xs = [(px - camera.cx) / camera.cx for px in (pair.left_px[0], pair.right_px[0])]
        x = max(xs, key=abs)
        y = (0.5 * (pair.left_px[1] + pair.right_px[1]) - camera.cy) / camera.cy
        out.append((pair.label, x, y))
    if detections is None:
        return tuple(out)
    cut: dict[str, dict[str, list[tuple[str, float, float]]]] = {}
    for u in analysis.pairing.unmatched:
        det = getattr(detections, u.eye)[u.index]
        if not det.touches_border(camera.width, camera.height):
            continue  # inside the view and yet one eye's alone: not evidence of leaving it
        if _is_paired_object(det, u.eye, analysis, detections):
            continue  # a second box of a paired object (the matcher's, beside the detector's own)
        x0, y0, x1, y1 = det.box
        x, y = (0.5 * (x0 + x1) - camera.cx) / camera.cx, (0.5 * (y0 + y1) - camera.cy) / camera.cy
        if x0 <= 1.0 or x1 >= camera.width - 1.0:  # the side it crosses (touches_border's margin)
            x = -1.0 if x0 <= 1.0 else 1.0
        else:
            y = -1.0 if y0 <= 1.0 else 1.0
        cut.setdefault(u.label, {"left": [], "right": []})[u.eye].append((u.label, x, y))
    # counted in both eyes, a grasper that pairs again a frame later would seem to have left the view
    # (one of two gone, near the edge) and start the policy's search for it
    for eyes in cut.values():
        out.extend(eyes["left"] if len(eyes["left"]) >= len(eyes["right"]) else eyes["right"])
    return tuple(out)


def _is_paired_object(det: Any, eye: str, analysis: FrameAnalysis, detections: StereoDetections) -> bool:
    """Whether ``det``, unpaired in ``eye``, overlaps a paired detection of its class in that eye by
    :data:`~ravencam.perception.stereo_match.SAME_OBJECT_IOU`: a box matched from the other eye can pair
    while the eye's own box of that object stays alone (``complete_stereo`` replaces such a box where it
    sees both; detections from elsewhere may still hold two)."""
    from ravencam.perception.metrics import box_iou
    from ravencam.perception.stereo_match import SAME_OBJECT_IOU

    boxes = [
        getattr(detections, eye)[getattr(pair, eye)].box
        for pair in analysis.pairing.pairs
        if pair.label == det.label
    ]
    return bool(boxes) and float(box_iou(np.array([det.box]), np.array(boxes)).max()) >= SAME_OBJECT_IOU


def _tracked(
    analysis: FrameAnalysis, detections: StereoDetections
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Per paired object (as :func:`_normalised_objects`): the age of the detection behind it and its
    tracking quality, the older and worse of its two eyes; empty when nothing is tracked."""
    ages, quality = [], []
    for pair in analysis.pairing.pairs:
        dl, dr = detections.left[pair.left], detections.right[pair.right]
        age = [d.age_s for d in (dl, dr) if d.age_s is not None]
        q = [d.quality for d in (dl, dr) if d.quality is not None]
        ages.append(max(age, default=0.0))
        quality.append(min(q, default=1.0))
    if not any(d.age_s is not None for d in (*detections.left, *detections.right)):
        return (), ()
    return tuple(ages), tuple(quality)


def _arm_limits(arm: ArmLink | None, most_steps: int, letters: str = MOVES) -> dict[str, Limit]:
    """The moves of ``letters`` the arm cannot make in full now (:class:`Limit` per letter: how many of
    ``most_steps`` steps of a zoom, or of the one step of a tilt or pan, still go); empty without an arm,
    or one that cannot say."""
    at_limit = getattr(arm, "at_limit", None)
    if at_limit is None:
        return {}
    out = {}
    for letter in dict.fromkeys(letters):
        steps = most_steps if AXIS_OF[letter] == "zoom" else 1
        blocked = at_limit(letter * steps)
        if letter not in blocked:
            continue
        go = steps - 1
        while go > 0 and letter in at_limit(letter * go):
            go -= 1
        out[letter] = Limit(go, blocked[letter])
    return out


def _within_limits(arm: ArmLink, decision: PolicyDecision) -> tuple[PolicyDecision, str]:
    """The decision without the moves that would clamp at a joint limit now (the driver would refuse
    them, and the letters after them; of a zoom of several steps, the steps that fit still go), and a
    sentence naming those; ``(decision, "")`` when none would, or when the arm cannot say (``at_limit`` is
    optional in :class:`ArmLink`). The policy's own filter (:func:`within_limits`) on limits read again:
    the arm may have moved since the policy read them."""
    if not decision.commands:
        return decision, ""
    limits = _arm_limits(arm, max(1, decision.zoom_steps), decision.commands)
    checked = within_limits(replace(decision, at_limit=""), limits)
    return replace(checked, at_limit=decision.at_limit), checked.at_limit


class DriveLoop:
    """One closed-loop step per frame.

    Args:
        settings: the configuration (camera, mount, pairing, rules, policy).
        arm: the arm driver (``None``: no arm; proposals are made from ``pose`` given to :meth:`step`).
        autonomy: ``on`` sends the policy's moves; ``shadow`` proposes and logs without moving; ``off``
            only logs frames and detections. Ignored when ``controls`` is given.
        controls: autonomy and STOP, settable from other threads, read once per step.
        clock: ``() -> s`` on the same clock as the frames' ``t_s`` and the arm's states.
        pedal_pause_s: after a pedal is released, autonomy stays paused this long.
    """

    def __init__(
        self,
        settings: Settings,
        arm: ArmLink | None = None,
        *,
        autonomy: Autonomy = "on",
        controls: LoopControls | None = None,
        clock: Callable[[], float] = time.monotonic,
        pedal_pause_s: float = 2.0,
    ) -> None:
        self.controls = controls if controls is not None else LoopControls(autonomy)
        self.settings = settings
        self.arm = arm
        self.clock = clock
        self.pedal_pause_s = pedal_pause_s
        self.policy = CameraPolicy(settings.policy, settings.control)
        self._paused_until = -np.inf

    @property
    def autonomy(self) -> str:
        return self.controls.autonomy

    def step(
        self,
        frame: StereoFrame,
        perceive: Perceive,
        pose: CameraPose | None = None,
        *,
        capture_s: float = 0.0,
    ) -> StepRecord:
        """Run one frame through the loop. ``pose`` overrides the arm's pose at the frame's time;
        ``capture_s`` is how long the frame took to arrive (the capture stage's latency)."""
        autonomy, held = self.controls.autonomy, self.controls.held
        latency = {"capture": capture_s}
        t0 = self.clock()
        detections = perceive(frame)
        t1 = self.clock()
        latency["perception"] = t1 - t0

        pedals, arm_state = 0, None
        if pose is None and self.arm is not None:
            state = self.arm.state_at(frame.t_s) or self.arm.state
            if state is not None:
                pose, pedals = state.pose, state.pedals
                arm_state = _arm_json(state)
            current = self.arm.state
            if current is not None:
                pedals = pedals or current.pedals
        camera_pose = camera_pose_of(pose, self.settings) if pose is not None else None
        record = StepRecord(
            frame.index,
            frame.t_s,
            camera_pose,
            pedals,
            autonomy,
            detections,
            None,
            None,
            latency_s=latency,
            truth=frame.truth,
            arm=arm_state,
            arm_pose=pose,
        )
        if autonomy == "off":
            return record
        if camera_pose is None:
            record.refused = "no arm state yet"
            return record

        analysis = analyze_frame(detections, settings=self.settings, camera_pose=camera_pose)
        t2 = self.clock()
        latency["geometry"] = t2 - t1
        record.analysis = analysis
        obs = Observation(
            frame.t_s,
            analysis.proposal,
            _normalised_objects(analysis, self.settings.camera, detections),
            *_tracked(analysis, detections),
            limits=_arm_limits(self.arm, max(1, self.settings.policy.far_zoom_out_steps)),
        )
        now = self.clock()
        if pedals:
            self._paused_until = now + self.pedal_pause_s
            self.policy.reset()
        decision = self.policy.step(obs, now)
        t3 = self.clock()
        latency["policy"] = t3 - t2
        record.decision = decision
        if now < self._paused_until:  # the pedal wins over autonomy and the controls
            record.refused = "a pedal is (or was just) pressed: autonomy paused"
        elif held is not None:
            record.refused = f"holding: {held}"
        elif autonomy == "on" and self.arm is not None:
            # the policy left out the moves that would clamp (decision.at_limit); the arm may have moved
            # since the policy read its limits, and the driver would refuse what clamps now
            send, clamps = _within_limits(self.arm, decision)
            notes = [decision.at_limit, clamps]
            if send.commands:
                try:
                    self.arm.send(send)
                    record.sent = send.commands
                except ArmError as err:
                    notes.append(str(err))
            record.refused = "; ".join(filter(None, notes)) or None
        latency["command"] = self.clock() - t3
        return record
