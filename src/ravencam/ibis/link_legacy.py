"""The legacy protocol's link (the original IBIS firmware) behind :class:`~ravencam.ibis.driver.ArmDriver`.

The original reports no joints, so the link dead-reckons them: from the boot pose when it saw the boot
banner, otherwise from joints recovered from the telemetry with the original's own inverse kinematics
(:func:`ravencam.ibis.recover.recover_joints`). Each sent letter extends the estimate; each telemetry
block must match the estimate before or after one of the unconfirmed letters, or moves stop.

A recovered estimate is only as exact as the telemetry's two decimals: the top servo angle it fits can
be off by a little, which the original's truncation of the actuator position can turn into one actuator
unit (0.055 in of extension). So a recovered estimate is compared with a tolerance of
:data:`RECOVERED_TOLERANCE_IN` (still far below a zoom or tilt step's 0.25 in; the base, exact on its
0.02 rad grid, keeps ``legacy_tolerance_in``), and it is resynchronised to the telemetry whenever the arm
is idle.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis.recover import recover_joints
from ravencam.ibis.state import ArmState

__all__ = ["LegacyLink", "RECOVERED_TOLERANCE_IN"]

MAX_PENDING = 8  # unconfirmed legacy moves (the Uno's 64-byte buffer holds far more)
CONFIRM_BLOCKS = 4  # blocks without progress on pending legacy moves before a loss is declared
RECOVERED_TOLERANCE_IN = 0.08  # one actuator unit (0.055 in) and the printing's rounding


class LegacyLink:
    """One original-firmware arm behind a driver."""

    name = "legacy"
    variant = kin.ORIGINAL
    other_markers = (b"$T,", b"$B,")  # the framed firmware's output
    boot = None
    fatal = None
    firmware_name = "original IBIS"

    def __init__(self, driver) -> None:
        self.d = driver
        self._estimates: deque[kin.Joints] = deque()
        self._homed = False  # the estimate is known: from the banner, or recovered
        self._recovered = False  # ... and it was recovered from telemetry (approximate)
        self._unrecoverable: str | None = None
        self._mismatch_run = 0
        self._stalled_blocks = 0
        self._inconsistent: str | None = None

    # --- life cycle (driver lock held) -----------------------------------------------------------------
    def new_parser(self) -> P.LegacyParser:
        return P.LegacyParser()

    def on_open(self) -> None:
        pass

    def on_close(self) -> None:
        pass  # the original has no stop: what it received it carries out

    def on_link_down(self) -> None:
        self._homed = False
        self._recovered = False
        self._estimates.clear()

    def ready(self) -> bool:
        return self._homed or self._unrecoverable is not None

    def not_ready_reason(self) -> str:
        return "no legacy telemetry block from which the joints could be known"

    def tick(self, now: float) -> None:
        pass

    # --- messages (reader thread) ----------------------------------------------------------------------
    def on_message(self, m, now: float) -> None:
        d = self.d
        if isinstance(m, P.LegacyBanner):
            with d._cond:
                # The original restarts from its start pose: dead reckoning starts over from there.
                self._home(kin.start_joints(kin.ORIGINAL, d.settings.geometry), recovered=False)
                d._restart_clock()
                d._cond.notify_all()
            return
        if not isinstance(m, P.LegacyTelemetry):
            return
        geometry = d.settings.geometry
        with d._cond:
            d._note_firmware_time(m.time_ms, now)
            if not self._homed:
                self._recover(m)
            joints = self._dead_reckon(m) if self._homed else None
            pose = kin.camera_pose(m.base_rad, m.camera_in, m.sight, geometry)
            limits = kin.limits_now(joints, geometry) if joints else 0
            d._publish(ArmState(now, m.time_ms, pose, joints, limits, 0, max(0, len(self._estimates) - 1), m))

    def _home(self, joints: kin.Joints, recovered: bool) -> None:
        self._estimates = deque([joints])
        self._homed = True
        self._recovered = recovered
        self._unrecoverable = None
        self._mismatch_run = 0
        self._stalled_blocks = 0
        self._inconsistent = None

    def _recover(self, m: P.LegacyTelemetry) -> None:
        """The arm did not just reset (no banner): its joints from this block (lock held)."""
        d = self.d
        found = recover_joints(m.base_rad, m.camera_in, m.sight, d.settings.geometry)
        if found is None:
            if self._unrecoverable is None:
                self._unrecoverable = (
                    f"the legacy telemetry (base {m.base_rad:.2f} rad, camera ({m.camera_in[0]:.2f}, "
                    f"{m.camera_in[1]:.2f}) in, sight ({m.sight[0]:.2f}, {m.sight[1]:.2f})) fits no joint state "
                    "of the original firmware's kinematics (arm.geometry differs from this arm's?), so the "
                    "joints are unknown: reset the arm by reopening the port"
                )
                d._warn(self._unrecoverable)
                d._cond.notify_all()
            return
        self._home(found.joints, recovered=True)
        d.counters.legacy_recoveries += 1
        d._log(d.clock.now(), {"kind": "legacy_recovery", "error_in": round(found.error, 4),
                               "joints": found.joints.__dict__})  # fmt: skip

    def _tolerances(self) -> tuple[float, float]:
        """(base rad, planar in) for comparing the estimate with telemetry."""
        tol = self.d.settings.legacy_tolerance_in
        return tol, (RECOVERED_TOLERANCE_IN if self._recovered else tol)

    def _dead_reckon(self, m: P.LegacyTelemetry) -> kin.Joints:
        """Match telemetry to the estimate before or after each unconfirmed move (lock held)."""
        d = self.d
        base_tol, tol = self._tolerances()
        geometry = d.settings.geometry
        for i, joints in enumerate(self._estimates):
            planar = kin.forward(joints.z_in, joints.top_rad, joints.bottom_rad, geometry)
            planar_error = max(
                float(np.max(np.abs(planar.camera_in - np.asarray(m.camera_in)))),
                float(np.max(np.abs(planar.sight - np.asarray(m.sight)))),
            )
            if abs(joints.base_rad - m.base_rad) <= base_tol and planar_error <= tol:
                for _ in range(i):
                    self._estimates.popleft()
                self._mismatch_run = 0
                if (
                    self._recovered
                    and len(self._estimates) == 1
                    and planar_error > d.settings.legacy_tolerance_in
                ):
                    # Idle: resynchronise the approximate estimate to what the arm prints.
                    found = recover_joints(
                        m.base_rad, m.camera_in, m.sight, geometry, near=self._estimates[0]
                    )
                    if found is not None:
                        self._estimates[0] = found.joints
                # The original takes one queued byte per loop: moves pending but none confirmed for
                # several blocks means a byte was lost or garbled into a non-command.
                self._stalled_blocks = 0 if i or len(self._estimates) == 1 else self._stalled_blocks + 1
                if self._stalled_blocks >= CONFIRM_BLOCKS and self._inconsistent is None:
                    self._inconsistent = (
                        f"legacy dead reckoning: {len(self._estimates) - 1} sent moves not carried out after "
                        f"{self._stalled_blocks} telemetry blocks; the arm lost a command. Moves are stopped: "
                        "reset the arm (reopen the port) to re-home"
                    )
                    d.counters.legacy_mismatches += 1
                    d._warn(self._inconsistent)
                return self._estimates[0]
        # A lone garbled block (the legacy line has no checksum) is tolerated; two in a row are not.
        self._mismatch_run += 1
        if self._mismatch_run >= 2 and self._inconsistent is None:
            first = self._estimates[0]
            expected = kin.forward(first.z_in, first.top_rad, first.bottom_rad, geometry).camera_in
            self._inconsistent = (
                f"legacy dead reckoning disagrees with telemetry: expected the camera at "
                f"({expected[0]:.2f}, {expected[1]:.2f}) in, the arm reports ({m.camera_in[0]:.2f}, "
                f"{m.camera_in[1]:.2f}) in (tolerance {tol} in); the arm moved on its own (pedals?) or "
                "lost a command. Moves are stopped: reset the arm (reopen the port) to re-home"
            )
            d.counters.legacy_mismatches += 1
            d._warn(self._inconsistent)
        return self._estimates[0]

    # --- checks (driver lock held) ---------------------------------------------------------------------
    def refusal(self) -> str | None:
        if not self._homed:
            why = self._unrecoverable or "no telemetry block yet from which to recover the joints"
            return f"the arm's state is unknown ({why})"
        if self._inconsistent:
            return self._inconsistent
        if len(self._estimates) > MAX_PENDING:
            return f"{len(self._estimates) - 1} earlier moves not yet confirmed"
        return None

    def joints_for_check(self, state) -> kin.Joints:
        return self._estimates[-1]

    def idle(self, state) -> bool:
        return len(self._estimates) <= 1

    @property
    def joints_source(self) -> str:
        return "recovered from telemetry, then dead reckoning" if self._recovered else "dead reckoning"

    # --- commands --------------------------------------------------------------------------------------
    def jog(self, move: str, steps: int) -> None:
        d = self.d
        if not d.dry_run:
            with d._cond:
                for _ in range(steps):
                    joints, _ = kin.step(self._estimates[-1], move, kin.ORIGINAL, d.settings.geometry)
                    self._estimates.append(joints)
        d._write(P.encode_legacy(move) * steps, f"{move}×{steps}")
        return None

    def stop(self) -> None:
        return None  # nothing to send: the original has no stop; the driver sends no further moves
