"""The temporal camera policy: turns a stream of single-frame proposals into safe, steady moves.

The paper decides each frame alone, so a centroid hovering at a threshold makes the camera hunt back
and forth, and a single missed detection moves it. This policy adds, each switched off by
``policy.enabled = false`` (the ``paper`` preset):

- smoothing of the centroid (u, v) and mean radius, in units of h_visible, with time constant tau;
- hysteresis: a started move goes on until its value is back well inside the threshold (enter > exit);
- a minimum dwell: a new move (or a reversal) must be proposed for ``min_dwell_s`` before it is sent
  (a zoom out to keep an object in view or to find one excepted: it is the safe way, and every frame
  of waiting is a frame without the object), and no move undoes one sent on its axis less than
  ``min_reversal_s`` ago (zoom out excepted);
- a command-rate limit and a motion budget (moves per minute);
- the arm's joint limits: a move that would clamp at one now (``Observation.limits``) is not decided,
  a zoom of several steps keeps the steps that fit, and what was dropped is said
  (``PolicyDecision.at_limit``): the rate limit, the motion budget, the reversal rule and the search's
  budget count only the moves that can go (at the end of the zoom, a keep-in-view zoom out wanted on
  every frame would otherwise spend the budget that a pan needs);
- hold when perception is stale or sees too few objects: the frame is older than ``stale_after_s``, or
  the detection behind an object is, unless the object is tracked (docs/closed-loop.md, Tracking) with a
  quality of at least ``track_min_quality`` and its detection is younger than ``track_max_age_s``;
- keep in view: an object nearer an image edge than ``edge_zoom_out`` zooms the camera out, whatever
  the centroid says; by ``far_zoom_out_steps`` steps in one command where the object lies beyond 0.9 of
  the half view or is cut by the border (partly out of view already, or about to be);
- lost-object recovery: an object that left the view near an edge is remembered; the camera zooms out
  (by ``far_zoom_out_steps`` a command: it is out of view; and, with nothing in view, pans/tilts toward
  where it left) to find it, then the rules re-centre;
  while it is searched for, no pan or tilt turns the view away from the edge where it left (the
  centroid of the objects still in view would otherwise push it further out), as none pushes an
  object beyond the ``edge_zoom_out`` line further out.

Time is never read from a clock here: each :meth:`CameraPolicy.step` gets ``now_s``, the caller's clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from ravencam.config.policy import PolicyConfig
from ravencam.config.rules import ControlRules
from ravencam.control.proposal import COMMAND_LETTERS, Proposal
from ravencam.moves import LETTER_OF, NAME_OF, OPPOSITE, WORD_OF

__all__ = ["Limit", "Observation", "PolicyDecision", "CameraPolicy", "within_limits"]

_AXES = ("zoom", "tilt", "pan")
_EDGE_HYSTERESIS = 0.05  # an edge-triggered zoom out goes on until the object is this much further in
_EDGE_ZOOM_IN_MARGIN = 0.2  # no zoom in while an object is this close to the edge-zoom-out line
_CUT = 1.0 - 1e-6  # an object at the border (the loop places one that an eye sees cut there): partly out
_FAR = 0.9  # an object this far out of the half view is out of it in one eye, or soon: the longer zoom out


def _steps(n: int) -> str:
    return f" {n} steps" if n > 1 else ""


@dataclass(frozen=True)
class Limit:
    """A move the arm cannot make in full from where it is: ``steps`` of it still go (0: none) before the
    joint limit that ``why`` names (``"it would clamp at actuator_min (limits: …)"``)."""

    steps: int
    why: str


@dataclass(frozen=True)
class Observation:
    """What the policy sees of one frame.

    ``time_s`` is the frame's capture time on the caller's clock; ``proposal`` the single-frame proposal
    (its numbers are used, its decision only when the policy is off); ``objects`` the seen objects as
    ``(label, x, y)`` in normalised image coordinates (−1 … 1 from the centre to the edge, y down) of
    both eyes: x the eye in which the object lies further out (the left eye sees it furthest right, the
    right eye furthest left), y the mean of the eyes' rows; used to remember where an object left the
    view. After the paired objects it may list objects seen by one eye only where their box is cut by
    the image's border (partly out of view: the other eye cannot see them), at ±1 on the axis they
    cross, each object once (the policy counts each class's objects from frame to frame: one listed
    twice that is then paired once would seem to have left the view). ``detection_age_s`` and
    ``quality``, per paired object of ``objects`` when they are tracked: the age at ``time_s`` of the
    detection behind it and its tracking quality (0 … 1); empty when every object was detected in this
    very frame. ``limits``: per move letter (``I O U D L R``) that the arm cannot make
    in full now, a :class:`Limit` (``ArmDriver.at_limit``; empty: none known).
    """

    time_s: float
    proposal: Proposal
    objects: tuple[tuple[str, float, float], ...] = ()
    detection_age_s: tuple[float, ...] = ()
    quality: tuple[float, ...] = ()
    limits: Mapping[str, Limit] = field(default_factory=dict)


@dataclass(frozen=True)
class PolicyDecision:
    """The moves to send now (``"none"`` on an axis: nothing) and why."""

    zoom: str = "none"
    tilt: str = "none"
    pan: str = "none"
    reason: str = ""
    smoothed: tuple[float, float, float] | None = None  # (u, v, r) / h_visible
    zoom_steps: int = 1  # steps of the zoom in this one command (a zoom out for an object out of view)
    at_limit: str = ""  # the moves wanted but not decided, as they would clamp at a joint limit, and why

    @property
    def commands(self) -> str:
        """The letters to send: one per step (``"OOD"``: two zoom-out steps and a tilt down)."""
        steps = {"zoom": self.zoom_steps, "tilt": 1, "pan": 1}
        return "".join(
            COMMAND_LETTERS[m] * steps[a]
            for a, m in zip(_AXES, (self.zoom, self.tilt, self.pan))
            if m != "none"
        )


def _toward(x: float, y: float, edge: float) -> tuple[str, str]:
    """The pan and the tilt that turn the view toward ``(x, y)`` (normalised, y down) beyond ``edge``
    of the half view on that axis, else ``"none"``: pan right brings the right of the image in, tilt up
    the top."""
    pan = ("right" if x > 0 else "left") if abs(x) > edge else "none"
    tilt = ("up" if y < 0 else "down") if abs(y) > edge else "none"
    return pan, tilt


def within_limits(decision: PolicyDecision, limits: Mapping[str, Limit]) -> PolicyDecision:
    """``decision`` without the moves that would clamp at a joint limit (``limits``), a zoom cut to the
    steps that still go; ``at_limit`` says what was dropped and why, as the loop's refusal would have:
    ``"zoom out ×2 not sent: it would clamp at actuator_min (…)"``."""
    if not limits or not decision.commands:
        return decision
    moves = {axis: getattr(decision, axis) for axis in _AXES}
    zoom_steps, notes = decision.zoom_steps, []
    for axis, move in moves.items():
        letter = COMMAND_LETTERS.get(move)
        limit = limits.get(letter) if letter else None
        steps = zoom_steps if axis == "zoom" else 1
        if limit is None or limit.steps >= steps:
            continue
        note = f"{NAME_OF[letter]} ×{steps} not sent: {limit.why}"
        if limit.steps > 0:  # the steps before the limit still go
            zoom_steps = limit.steps
            note += f"; {NAME_OF[letter]} ×{limit.steps} sent"
        else:
            moves[axis] = "none"
        notes.append(note)
    if not notes:
        return decision
    return replace(
        decision,
        **moves,
        zoom_steps=zoom_steps if moves["zoom"] != "none" else 1,
        at_limit="; ".join(filter(None, [decision.at_limit, *notes])),
    )


@dataclass
class _Lost:
    x: float
    y: float
    since_s: float


@dataclass
class _State:
    smoothed: tuple[float, float, float] | None = None
    smoothed_t: float | None = None
    active: dict[str, str] = field(default_factory=lambda: dict.fromkeys(_AXES, "none"))
    pending: dict[str, tuple[str, float]] = field(default_factory=dict)
    sent: deque = field(default_factory=deque)
    last_objects: tuple[tuple[str, float, float], ...] = ()
    lost: dict[str, list[_Lost]] = field(default_factory=dict)
    missing: dict[str, float] = field(default_factory=dict)  # expected class → since when unseen
    given_up: set[str] = field(default_factory=set)  # expected classes searched for in vain
    recovery_moves: int = 0
    searching: bool = False
    last_sent: dict[str, tuple[str, float]] = field(default_factory=dict)  # axis → (move, when)


class CameraPolicy:
    """Stateful policy over a stream of :class:`Observation`; see the module doc."""

    def __init__(self, config: PolicyConfig = PolicyConfig(), rules: ControlRules = ControlRules()) -> None:
        self.config = config
        self.rules = rules
        self._s = _State()

    def reset(self) -> None:
        """Forget everything (after a pedal takes over, a reconnect, or a new scene)."""
        self._s = _State()

    @property
    def lost_labels(self) -> tuple[str, ...]:
        """Classes being looked for: objects that left the view, and expected classes not in view."""
        return tuple(
            sorted({k for k, v in self._s.lost.items() if v} | (set(self._s.missing) - self._s.given_up))
        )

    def step(self, obs: Observation, now_s: float) -> PolicyDecision:
        """The moves to send at ``now_s`` for the newest observation."""
        p, cfg = obs.proposal, self.config
        if not cfg.enabled:
            decision = PolicyDecision(p.zoom, p.tilt, p.pan, "policy off: the frame's proposal")
            return self._sent(within_limits(decision, obs.limits), now_s)
        age = now_s - obs.time_s
        if age > cfg.stale_after_s:
            self._hold()
            return PolicyDecision(reason=f"hold: perception is {age:.2f} s old > {cfg.stale_after_s:.2f} s")
        stale = self._stale_object(obs, age)
        if stale is not None:
            self._hold()
            return PolicyDecision(reason=stale)
        self._remember(obs)
        if p.n_objects < cfg.min_objects or p.h_visible_mm is None:
            return self._recover_blind(obs, now_s)
        want, reasons, urgent, far = self._want(obs)
        if self._s.recovery_moves >= cfg.recovery_max_moves:
            self._s.given_up |= set(self._s.missing)  # searched long enough: live without it
        held = sorted(set(self._s.missing) - self._s.given_up)
        if want["zoom"] == "in" and held:
            want["zoom"] = "none"  # zooming in can only push a missing grasper further out of view
            reasons.append(f"zoom in held: {', '.join(held)} not in view")
        # the edge guard's long zoom out for an object about to leave, else a search's for one out of view
        steps = cfg.far_zoom_out_steps if far else 1
        if self._searching(obs.time_s) and self._s.recovery_moves < cfg.recovery_max_moves:
            want["zoom"] = "out"
            steps = max(steps, self._search_steps())
            reasons.append(f"zoom out{_steps(steps)} to find {', '.join(self._sought(obs.time_s))}")
            urgent = True
        for axis, move, why in self._pushing_out(obs):
            if want[axis] == move:
                want[axis] = "none"
                reasons.append(f"{axis} {move} held: {why}")
        moves = self._dwell(want, obs.time_s, urgent_out=urgent)
        decision = PolicyDecision(
            moves["zoom"],
            moves["tilt"],
            moves["pan"],
            "; ".join(reasons),
            self._s.smoothed,
            zoom_steps=steps if moves["zoom"] == "out" else 1,
        )
        return self._limited(decision, now_s, obs.limits)

    # -- pieces ---------------------------------------------------------------------------------

    def _stale_object(self, obs: Observation, frame_age_s: float) -> str | None:
        """Why an object's detection is too old to act on, or None: older than ``stale_after_s``, and not
        tracked well enough (quality below ``track_min_quality``) or for too long (``track_max_age_s``)."""
        cfg = self.config
        for k, det_age in enumerate(obs.detection_age_s):
            age = frame_age_s + det_age
            if age <= cfg.stale_after_s:
                continue
            label = obs.objects[k][0] if k < len(obs.objects) else f"object {k}"
            q = obs.quality[k] if k < len(obs.quality) else 0.0
            if q < cfg.track_min_quality:
                return (
                    f"hold: the detection behind {label} is {age:.2f} s old > {cfg.stale_after_s:.2f} s "
                    f"and its tracking quality {q:.2f} < {cfg.track_min_quality:.2f}"
                )
            if age > cfg.track_max_age_s:
                return (
                    f"hold: the detection behind {label} is {age:.2f} s old > {cfg.track_max_age_s:.2f} s "
                    "(policy.track_max_age_s)"
                )
        return None

    def _hold(self) -> None:
        self._s.active = dict.fromkeys(_AXES, "none")
        self._s.pending.clear()

    def _smooth(self, t_s: float, values: tuple[float, float, float]) -> tuple[float, float, float]:
        s, tau = self._s, self.config.smoothing_tau_s
        if s.smoothed is None or tau == 0 or s.smoothed_t is None or t_s <= s.smoothed_t:
            s.smoothed, s.smoothed_t = values, t_s
            return values
        alpha = 1.0 - math.exp(-(t_s - s.smoothed_t) / tau)
        s.smoothed = tuple(a + alpha * (b - a) for a, b in zip(s.smoothed, values))  # type: ignore[assignment]
        s.smoothed_t = t_s
        return s.smoothed

    def _want(self, obs: Observation) -> tuple[dict[str, str], list[str], bool, bool]:
        """Each axis's wanted move from smoothed values, with hysteresis on every threshold; the reasons;
        whether the zoom out is the edge guard's (to keep an object in view), and whether the object it
        keeps lies beyond 0.9 of the half view (at the border, or cut by it: partly out of view)."""
        p, r, h = obs.proposal, self.rules, self.config.hysteresis
        hv = p.h_visible_mm
        u, v, rad = self._smooth(
            obs.time_s, (p.centroid_uv_mm[0] / hv, p.centroid_uv_mm[1] / hv, p.mean_radius_mm / hv)
        )
        active = self._s.active
        reasons = [f"u = {u:+.2f}, v = {v:+.2f}, r = {rad:.2f} (× h_visible)"]

        zoom = "none"
        if active["zoom"] == "out":
            zoom = "out" if rad > r.ring + r.band * (1 - h) else "none"
        elif rad > r.ring + r.band:
            zoom = "out"
        if zoom == "none":
            wants_in = rad < r.ring - r.band * (1 - h) if active["zoom"] == "in" else rad < r.ring - r.band
            guard = (p.nearest_depth_mm or 0.0) - r.zoom_step_mm < r.min_working_distance_mm
            if wants_in and guard:
                reasons.append("zoom in refused: minimum working distance")
            zoom = "in" if wants_in and not guard else "none"
        edge, edge_out, far = self.config.edge_zoom_out, False, False
        if edge < 1 and obs.objects:
            name, x, y = max(obs.objects, key=lambda o: max(abs(o[1]), abs(o[2])))
            reach = max(abs(x), abs(y))
            # the centroid rules let one object drift out while the others are centred: keep it in
            if reach > edge or (active["zoom"] == "out" and reach > edge - _EDGE_HYSTERESIS):
                zoom, edge_out, far = "out", True, reach >= _FAR
                where = (
                    "cut by the border" if reach >= _CUT else f"at {reach:.2f} of the half view > {edge:.2f}"
                )
                steps = self.config.far_zoom_out_steps if far else 1
                reasons.append(f"{name} {where}: zoom out{_steps(steps)} to keep it in view")
            elif zoom == "in" and reach > edge - _EDGE_ZOOM_IN_MARGIN:
                zoom = "none"
                reasons.append(f"zoom in held: {name} at {reach:.2f} of the half view would leave it")

        enter, leave = r.tolerance, r.tolerance * (1 - h)
        if r.tolerance_shape == "disk":
            outside = math.hypot(u, v) > enter
            enter_u = outside and abs(u) > enter / math.sqrt(2)
            enter_v = outside and abs(v) > enter / math.sqrt(2)
        else:
            enter_u, enter_v = abs(u) > enter, abs(v) > enter
        pan_dir, tilt_dir = ("right" if u > 0 else "left"), ("up" if v > 0 else "down")
        pan = pan_dir if (enter_u or (active["pan"] == pan_dir and abs(u) > leave)) else "none"
        tilt = tilt_dir if (enter_v or (active["tilt"] == tilt_dir and abs(v) > leave)) else "none"
        return {"zoom": zoom, "tilt": tilt, "pan": pan}, reasons, edge_out, far

    def _dwell(self, want: dict[str, str], t_s: float, urgent_out: bool = False) -> dict[str, str]:
        """A move that is not already going must be wanted for ``min_dwell_s`` before it starts
        (``urgent_out``: the zoom out, to keep an object in view or to find one, starts at once)."""
        s = self._s
        out = {}
        for axis in _AXES:
            w = want[axis]
            dwell = 0.0 if urgent_out and axis == "zoom" else self.config.min_dwell_s
            if w == "none":
                s.pending.pop(axis, None)
                s.active[axis] = "none"
            elif w != s.active[axis]:
                first = s.pending.get(axis)
                if first is None or first[0] != w:
                    s.pending[axis] = (w, t_s)
                    first = s.pending[axis]
                last = s.last_sent.get(axis)
                reversing = (
                    last is not None
                    and last[0] == WORD_OF[OPPOSITE[LETTER_OF[w]]]
                    and w != "out"  # zooming out is the safe way
                    and t_s - last[1] < self.config.min_reversal_s
                )
                if t_s - first[1] >= dwell and not reversing:
                    s.active[axis] = w
                    s.pending.pop(axis, None)
                else:
                    s.active[axis] = "none"  # a reversal stops first, then waits its dwell
            out[axis] = s.active[axis]
        return out

    def _limited(self, decision: PolicyDecision, now_s: float, limits: Mapping[str, Limit]) -> PolicyDecision:
        """Drop the moves that would clamp at a joint limit, then apply the command-rate limit and the
        motion budget to a decision that still moves."""
        decision = within_limits(decision, limits)
        if not decision.commands:
            return decision
        cfg, sent = self.config, self._s.sent
        while sent and now_s - sent[0] >= 60.0:
            sent.popleft()
        if sent and now_s - sent[-1] < 1.0 / cfg.max_command_rate_hz:
            return PolicyDecision(
                reason=f"{decision.reason}; wait: rate limit {cfg.max_command_rate_hz:g} Hz",
                smoothed=decision.smoothed,
                at_limit=decision.at_limit,
            )
        if len(sent) >= cfg.max_moves_per_minute:
            return PolicyDecision(
                reason=f"{decision.reason}; hold: motion budget {cfg.max_moves_per_minute}/min spent",
                smoothed=decision.smoothed,
                at_limit=decision.at_limit,
            )
        return self._sent(decision, now_s)

    def _sent(self, decision: PolicyDecision, now_s: float) -> PolicyDecision:
        if decision.commands:
            self._s.sent.append(now_s)
            for axis in _AXES:
                move = getattr(decision, axis)
                if move != "none":
                    self._s.last_sent[axis] = (move, now_s)
            if decision.zoom == "out" and self._s.searching:
                self._s.recovery_moves += decision.zoom_steps
        return decision

    # -- lost objects -----------------------------------------------------------------------------

    def _remember(self, obs: Observation) -> None:
        """Note objects that vanished near an edge; forget them once seen again or after remember_s."""
        s, cfg = self._s, self.config
        prev: dict[str, list[tuple[float, float]]] = {}
        for label, x, y in s.last_objects:
            prev.setdefault(label, []).append((x, y))
        now: dict[str, list[tuple[float, float]]] = {}
        for label, x, y in obs.objects:
            now.setdefault(label, []).append((x, y))
        for label in list(s.lost):
            back = len(now.get(label, ())) - len(prev.get(label, ()))  # objects of this class that came back
            keep = [x for x in s.lost[label] if obs.time_s - x.since_s <= cfg.remember_s]
            s.lost[label] = keep[max(back, 0) :]
            if not s.lost[label]:
                del s.lost[label]
        for label, positions in prev.items():
            current = now.get(label, [])
            missing = len(positions) - len(current)
            if missing <= 0:
                continue
            # the ones that left are those farthest from anything of their class still in view
            far = sorted(positions, key=lambda q: -min((math.dist(q, c) for c in current), default=math.inf))
            for x, y in far[:missing]:
                if max(abs(x), abs(y)) > cfg.edge_fraction:
                    s.lost.setdefault(label, []).append(_Lost(x, y, obs.time_s))
        seen = {label for label, _, _ in obs.objects}
        for label in cfg.expected:
            if label in seen:
                s.missing.pop(label, None)
                s.given_up.discard(label)
            else:
                s.missing.setdefault(label, obs.time_s)
        s.searching = bool(self._sought(obs.time_s))
        if not s.lost and not s.missing:
            s.recovery_moves = 0  # a new search gets a new budget
        s.last_objects = obs.objects

    def _sought(self, t_s: float) -> list[str]:
        """Labels missing for at least ``lost_after_s``: objects that left near an edge, expected classes."""
        lag = self.config.lost_after_s
        labels = {k for k, v in self._s.lost.items() for x in v if t_s - x.since_s >= lag}
        labels |= {
            k for k, since in self._s.missing.items() if t_s - since >= lag and k not in self._s.given_up
        }
        return sorted(labels)

    def _pushing_out(self, obs: Observation) -> list[tuple[str, str, str]]:
        """``(axis, move, why)``: the pans and tilts that would push an object beyond the edge line
        (``edge_zoom_out``) further out, or turn the view away from the edge where a remembered object
        left it. Pan right moves the view right and the image left; tilt up moves the image down."""
        out = []

        def away(x: float, y: float, edge: float, why: str) -> None:
            for axis, move in zip(("pan", "tilt"), _toward(x, y, edge)):
                if move != "none":
                    out.append((axis, WORD_OF[OPPOSITE[LETTER_OF[move]]], why))

        if self.config.edge_zoom_out < 1:
            for label, x, y in obs.objects:
                away(x, y, self.config.edge_zoom_out, f"{label} at the edge would leave the view")
        if self._s.recovery_moves < self.config.recovery_max_moves:  # until the search gives up
            for label, lost in sorted(self._s.lost.items()):
                for x in lost:
                    away(x.x, x.y, self.config.edge_fraction, f"{label} left the view on the other side")
        return out

    def _searching(self, t_s: float) -> bool:
        return bool(self._sought(t_s))

    def _recover_blind(self, obs: Observation, now_s: float) -> PolicyDecision:
        """Too few objects in view: look for a lost one (zoom out, toward where it left), or hold."""
        cfg, s = self.config, self._s
        if not (self._searching(obs.time_s) and s.recovery_moves < cfg.recovery_max_moves):
            self._hold()
            why = (
                "lost objects not found"
                if s.lost
                else f"{obs.proposal.n_objects} objects < {cfg.min_objects}"
            )
            return PolicyDecision(reason=f"hold: {why}")
        pan = tilt = "none"
        lost = [x for v in s.lost.values() for x in v]
        if lost:  # head toward where the last one left
            last = max(lost, key=lambda x: x.since_s)
            pan, tilt = _toward(last.x, last.y, cfg.edge_fraction)
        steps = self._search_steps()
        decision = PolicyDecision(
            "out",
            tilt,
            pan,
            f"recover: looking for {', '.join(self._sought(obs.time_s))}; zoom out{_steps(steps)}",
            zoom_steps=steps,
        )
        return self._limited(decision, now_s, obs.limits)

    def _search_steps(self) -> int:
        """Steps of a search's zoom out: the long one (``far_zoom_out_steps``: the object sought is out of
        view), within what is left of the search's ``recovery_max_moves``."""
        cfg = self.config
        return max(1, min(cfg.far_zoom_out_steps, cfg.recovery_max_moves - self._s.recovery_moves))
