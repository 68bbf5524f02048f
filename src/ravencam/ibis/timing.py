"""The firmware's timings and limits, defined once for the host (driver, simulator, docs).

They are the constants of ``firmware/arduino/ibis/controller.h`` and ``frame.h``; a test
(``tests/ibis/test_timing.py``) reads those headers and fails when the two disagree, so the firmware and
the host cannot drift apart.
"""

from __future__ import annotations

__all__ = [
    "FIRMWARE_NAME",
    "TELEMETRY_PERIOD_S",
    "STEP_PERIOD_S",
    "PEDAL_PERIOD_S",
    "HEARTBEAT_TIMEOUT_S",
    "HOLD_WITHIN_S",
    "ACK_HISTORY",
    "HOST_BODY_MAX",
    "LEGACY_LOOP_PERIOD_S",
    "LEGACY_PEDAL_PERIOD_S",
]

FIRMWARE_NAME = "ravencam-ibis/0.2.0"  # kFirmwareName
TELEMETRY_PERIOD_S = 0.020  # kTelemetryPeriodMs: a telemetry frame every 20 ms
STEP_PERIOD_S = 0.020  # kStepPeriodMs: a move's further steps, 20 ms apart
PEDAL_PERIOD_S = 0.080  # kPedalPeriodMs: a pedal step every 80 ms
HEARTBEAT_TIMEOUT_S = 0.200  # kHeartbeatTimeoutMs: host silence after which a running move holds
HOLD_WITHIN_S = 0.250  # kHoldWithinMs: the servo outputs stop changing within this of the last frame
ACK_HISTORY = 4  # kAckHistory: ended or rejected commands whose retries are answered, not executed
HOST_BODY_MAX = 32  # kHostBodyMax: the longest host frame body

# The original firmware (not ours, so no header to check against): one text block per loop at 9600 baud.
LEGACY_LOOP_PERIOD_S = 0.14
LEGACY_PEDAL_PERIOD_S = 0.14
