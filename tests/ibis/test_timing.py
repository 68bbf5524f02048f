"""The host's one definition of the firmware's timings (ravencam.ibis.timing) is the firmware's own."""

from __future__ import annotations

import re
from pathlib import Path

from ravencam.ibis import protocol as P
from ravencam.ibis import timing as T

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware" / "arduino" / "ibis"


def _constants(*names: str) -> dict[str, int]:
    text = "".join((FIRMWARE / name).read_text() for name in names)
    return {m[1]: int(m[2]) for m in re.finditer(r"const uint(?:8|16)_t (k\w+) = (\d+);", text)}


def test_timings_match_the_firmware_headers():
    c = _constants("controller.h", "frame.h")
    assert T.TELEMETRY_PERIOD_S * 1000 == c["kTelemetryPeriodMs"]
    assert T.STEP_PERIOD_S * 1000 == c["kStepPeriodMs"]
    assert T.PEDAL_PERIOD_S * 1000 == c["kPedalPeriodMs"]
    assert T.HEARTBEAT_TIMEOUT_S * 1000 == c["kHeartbeatTimeoutMs"]
    assert T.HOLD_WITHIN_S * 1000 == c["kHoldWithinMs"]
    assert T.ACK_HISTORY == c["kAckHistory"]
    assert T.HOST_BODY_MAX == c["kHostBodyMax"] == P.HOST_BODY_MAX
    assert P.PROTOCOL_VERSION == c["kProtocolVersion"]


def test_the_firmware_name_matches_the_sketch():
    source = (FIRMWARE / "controller.cpp").read_text()
    assert f'kFirmwareName[] = "{T.FIRMWARE_NAME}";' in source
