"""What the driver reports: the arm's state and the link's counters (no I/O)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ravencam.geometry.pose import CameraPose
from ravencam.ibis import kinematics as kin

__all__ = ["ArmState", "LinkCounters"]


@dataclass(frozen=True)
class ArmState:
    """The arm as last reported.

    ``t_s``: host clock when it arrived; ``firmware_ms``: the firmware's clock; ``joints``: reported
    (framed) or dead-reckoned (legacy; ``None`` while unknown); ``pose``: the camera's pose in the arm
    frame, mm; ``limits``/``pedals``: protocol bits (legacy: from the estimate / 0); ``steps_left``:
    steps of the running move (framed) or sent moves not yet seen in telemetry (legacy); ``message``:
    the telemetry it came from.
    """

    t_s: float
    firmware_ms: int
    pose: CameraPose
    joints: kin.Joints | None
    limits: int
    pedals: int
    steps_left: int
    message: Any = field(repr=False, compare=False)


@dataclass
class LinkCounters:
    """Link health: bytes, messages, errors, retries, reconnects and command round trips."""

    bytes_in: int = 0
    bytes_out: int = 0
    messages: int = 0
    parse_errors: int = 0
    crc_errors: int = 0
    seq_gaps: int = 0
    frames_missed: int = 0
    commands: int = 0
    retries: int = 0
    ack_timeouts: int = 0
    ack_mismatches: int = 0
    refused: int = 0
    stops: int = 0
    link_downs: int = 0
    reconnects: int = 0
    sessions: int = 0
    legacy_mismatches: int = 0
    legacy_recoveries: int = 0
    round_trips_s: deque = field(default_factory=lambda: deque(maxlen=2000), repr=False)

    def snapshot(self, parser_stats: dict[str, int] | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {k: v for k, v in self.__dict__.items() if k != "round_trips_s"}
        for key, value in (parser_stats or {}).items():
            if key != "bytes":  # the parser's byte count is bytes_in
                out[key] = out.get(key, 0) + value
        rtt = np.asarray(self.round_trips_s, dtype=np.float64)
        out["round_trip_p50_ms"] = float(np.percentile(rtt, 50) * 1000) if rtt.size else None
        out["round_trip_p99_ms"] = float(np.percentile(rtt, 99) * 1000) if rtt.size else None
        return out
