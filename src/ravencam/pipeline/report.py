"""Human-readable summaries of closed-loop figures and of the arm link's health over a run."""

from __future__ import annotations

from typing import Any

__all__ = ["summary_lines"]


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _num(x: float | None, fmt: str = ".2f") -> str:
    return "n/a" if x is None else format(x, fmt)


def summary_lines(
    metrics: dict[str, Any],
    perception: str | None = None,
    perception_metrics: dict[str, Any] | None = None,
    health: dict[str, Any] | None = None,
    timing: dict[str, Any] | None = None,
) -> list[str]:
    """The closed-loop figures as aligned ``name  value`` lines; with ``perception_metrics`` (a
    simulated run's :attr:`~ravencam.pipeline.demo.SimRun.perception_metrics`) the model's too; with
    ``timing`` (:func:`~ravencam.pipeline.perceiver.timing_figures`) first the mode that produced every
    figure and how the run kept up."""
    m = metrics
    rows = _timing_rows(timing) if timing else []
    rows += [
        ("steps", f"{m['steps']} ({_num(m['duration_s'], '.1f')} s)"),
        ("perception", perception or "-"),
        ("positions scored from", m.get("positions_from") or "-"),
        ("commands sent", f"{m['commands']} ({_num(m['moves_per_minute'], '.1f')} per minute)"),
        ("frames with every object in view", _pct(m["in_view_share"])),
        (
            "centring error (× h_visible)",
            f"median {_num(m['centring_error_median'])}, p90 {_num(m['centring_error_p90'])}",
        ),
        ("settled at step", "never" if m["settle_step"] is None else str(m["settle_step"])),
        ("reversals", f"{m['reversals']} ({m['reversals_after_settle']} after settling)"),
    ]
    for stage, lat in m["latency"].items():
        rows.append(
            (
                f"latency {stage}",
                f"median {_num(lat['median_ms'], '.1f')} ms, p99 {_num(lat['p99_ms'], '.1f')} ms",
            )
        )
    if perception_metrics is not None:
        rows += _perception_rows(perception_metrics)
    if health:
        rows += _health_rows(health)
    width = max(len(k) for k, _ in rows)
    return [f"{k:<{width}}  {v}" for k, v in rows]


def _perception_rows(perception: dict[str, Any]) -> list[tuple[str, str]]:
    """A model's accuracy on a simulated run's frames (both eyes, against the renderer's truth)."""
    p = perception
    rms, tip = p["rms_centre_error_px"], p["tip_error_px"]
    groups = ", ".join(f"{g}s {_pct(v['accuracy'])}" for g, v in p["per_group"].items())
    confusion = ", ".join(f"{g}s {_pct(v['rate'])}" for g, v in p["group_confusion"].items())
    rows = [
        (
            "perception accuracy (paper's)",
            f"{_pct(p['accuracy'])} of objects in {p['images']} images ({groups})",
        ),
        (
            "centre RMS error (px)",
            f"horizontal {_num(rms['horizontal'], '.2f')}, vertical {_num(rms['vertical'], '.2f')}",
        ),
        ("grasper tip error (px)", f"median {_num(tip['median'], '.2f')} over {tip['count']} tips"),
        ("class confusion in a group", confusion or "-"),
    ]
    return rows


def _health_rows(health: dict[str, Any]) -> list[tuple[str, str]]:
    """The arm link over a run (:attr:`~ravencam.pipeline.drive.DriveResult.health`)."""
    silent = " (SILENT past the limit)" if health["silent"] else ""
    rows = [
        (
            "arm link",
            f"{'up' if health['link_up'] else 'DOWN'} at the end; longest silence "
            f"{health['longest_silence_s']:.2f} s (limit {health['silent_limit_s']:g} s){silent}",
        ),
        ("steps refused or held", _refused(health)),
    ]
    return rows


def _refused(health: dict[str, Any]) -> str:
    """The steps refused or held, and how many of them wanted a move a joint limit forbids (a camera at
    the end of its zoom with a grasper at the border wants one on nearly every step)."""
    n, at_limit = health["refused_steps"], health.get("at_limit_steps", 0)
    return f"{n} ({at_limit} wanted a move at a joint limit)" if at_limit else str(n)


def _timing_rows(timing: dict[str, Any]) -> list[tuple[str, str]]:
    """The mode of the run and how it kept up: decisions, detections, skipped frames, detection ages."""
    t = timing
    how = (
        "the scene waits for perception"
        if t["mode"] == "lockstep"
        else "the scene runs on the clock while perception works"
    )
    return [
        ("mode", f"{t['mode']} ({how})"),
        ("decisions", f"{_num(t['decisions_hz'], '.1f')} Hz over {t['steps']} steps"),
        (
            "detections",
            f"{_num(t['detections_hz'], '.2f')} Hz ({t['detections']}; {t['dropped_frames']} frames "
            "skipped while the detector worked)",
        ),
        *_per_eye_row(t),
        (
            "detection age behind objects",
            f"median {_num(t['detection_age_median_s'])} s, p90 {_num(t['detection_age_p90_s'])} s",
        ),
        ("held for staleness", _stale_holds(t)),
    ]


def _stale_holds(t: dict[str, Any]) -> str:
    """The steps held for staleness after the first detection, and how many of them came while the
    policy's rate limit would have sent nothing anyway (a hold that kept the arm from no move)."""
    held, in_wait = t["stale_holds_after_first_detection"], t.get("stale_holds_in_rate_wait")
    line = f"{_count(held, 'step')} after the first detection"
    if held and in_wait is not None:
        line += f" ({in_wait} within the rate limit's wait after a command)"
    return line


def _per_eye_row(t: dict[str, Any]) -> list[tuple[str, str]]:
    """The objects the detections found in each eye, and the right eye's share of the left eye's (in
    ``left+match``, the share of the left eye's objects the stereo matcher placed in the right)."""
    left, right = t.get("detected_left"), t.get("detected_right")
    if left is None or right is None:
        return []
    share = f" ({100 * right / left:.0f} % of the left eye's)" if left else ""
    return [("objects detected per eye", f"left {left}, right {right}{share}")]


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
