"""IBIS link benchmarks: parser throughput and command round trips. Prints a table.

    .venv/bin/python bench/ibis.py [--quick]

Parser throughput is measured on long recorded-like streams fed in 64-byte chunks (as the reader gets
them) and in one piece, and compared with the serial line rates it must keep up with (issue 4 asks
for ≥ 1 MB/s, 1,000× the 9,600-baud line). Round trips are ``driver.jog`` calls, from the write of a
one-step move frame to its acknowledgement, against the simulator (in process and over a pty) and
against the real firmware in simavr when its Debian packages are installed. Legacy joint recovery
(``ravencam.ibis.recover``) is timed against the original firmware's 0.14 s telemetry period.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ravencam.config.arm import ArmSettings
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.legacy import LegacyParser, LegacyTelemetry, format_legacy_block
from ravencam.ibis.sim import ArmSimulator, PtyServer, close_url, serve_url

LINE_9600 = 960.0  # bytes/s of 9600 baud 8N1
LINE_115200 = 11_520.0


def framed_stream(frames: int) -> bytes:
    joints = kin.start_joints()
    out = bytearray()
    for i in range(frames):
        joints, _ = kin.step(joints, "IIIUUDLR"[i % 8])
        camera_mm, sight = kin.arm_pose(joints)
        out += P.format_telemetry(
            P.Telemetry(
                i & 0xFFFF,
                20 * i,
                joints.base_rad,
                joints.bottom_rad,
                round(joints.top_rad, 4),
                joints.actuator_pos,
                round(joints.z_in * 25.4, 1),
                tuple(round(float(c), 1) for c in camera_mm),
                tuple(round(float(c), 4) for c in sight),
                kin.limits_now(joints),
                0,
                i & 0xFFFF,
                0,
                0,
            )  # fmt: skip
        )
        if i % 5 == 0:
            out += P.format_ack(P.Ack(i & 0xFFFF, "DONE", 1, 0, "I", 1))
    return bytes(out)


def legacy_stream(blocks: int) -> bytes:
    joints = kin.start_joints(kin.ORIGINAL)
    out = bytearray(b"IBIS initialized\r\n")
    for i in range(blocks):
        joints, _ = kin.step(joints, "IIIUUDLR"[i % 8], kin.ORIGINAL)
        planar = kin.forward(joints.z_in, joints.top_rad, joints.bottom_rad)
        block = LegacyTelemetry(140 * i, joints.base_rad, tuple(planar.camera_in), tuple(planar.sight))
        out += format_legacy_block(block, after=("xIn", "bottomServoMove", "topServoMove"))
    return bytes(out)


def throughput(parser_cls, data: bytes, chunk: int | None, repeats: int) -> tuple[float, int]:
    best = math.inf
    messages = 0
    for _ in range(repeats):
        parser = parser_cls()
        t0 = time.perf_counter()
        if chunk is None:
            messages = len(parser.feed(data))
        else:
            messages = sum(len(parser.feed(data[i : i + chunk])) for i in range(0, len(data), chunk))
        best = min(best, time.perf_counter() - t0)
    return len(data) / best, messages


def round_trips(driver: ArmDriver, count: int) -> np.ndarray:
    driver.wait_for_state(timeout_s=5.0)
    for i in range(count):
        driver.jog("L" if i % 2 else "R")
    return np.asarray(driver.counters.round_trips_s) * 1000.0


def legacy_recovery(count: int) -> tuple[str, str, str, str, str]:
    """Joints recovered from legacy telemetry: the full search once per port opening, the narrow one
    (known bottom angle) when the arm is idle; as a share of the original's 0.14 s telemetry period."""
    from ravencam.ibis.legacy import arduino_float
    from ravencam.ibis.recover import recover_joints

    rng = np.random.default_rng(0)
    blocks, truths = [], []
    for _ in range(count):
        j = kin.start_joints(kin.ORIGINAL)
        for move in rng.choice(list("IOUDLR"), size=int(rng.integers(0, 60))):
            j, _ = kin.step(j, str(move), kin.ORIGINAL)
        planar = kin.forward(j.z_in, j.top_rad, j.bottom_rad)
        r = lambda v: float(arduino_float(float(v)))  # noqa: E731 - the telemetry's printing
        blocks.append((r(j.base_rad), (r(planar.camera_in[0]), r(planar.camera_in[1])),
                       (r(planar.sight[0]), r(planar.sight[1]))))  # fmt: skip
        truths.append(j)
    t0 = time.perf_counter()
    found = [recover_joints(*block) for block in blocks]
    full_s = (time.perf_counter() - t0) / count
    t0 = time.perf_counter()
    for block, f in zip(blocks, found):
        recover_joints(*block, near=f.joints)
    near_s = (time.perf_counter() - t0) / count
    exact = sum(
        f is not None
        and abs(f.joints.bottom_rad - t.bottom_rad) < 1e-9
        and abs(f.joints.base_rad - t.base_rad) < 1e-9
        for f, t in zip(found, truths)
    )
    return (
        "legacy joint recovery",
        f"{full_s * 1000:.1f} ms full",
        f"{near_s * 1000:.2f} ms when idle",
        f"{full_s / 0.14:.1%} of a 0.14 s block",
        f"{exact}/{count} bottom+base exact",
    )


def fast_settings() -> ArmSettings:
    # The bench measures the link, not the driver's command-rate limit.
    return ArmSettings(protocol="framed", max_command_rate_hz=1000, open_timeout_s=5.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller streams and fewer round trips")
    args = parser.parse_args()
    frames, repeats, trips = (2000, 2, 50) if args.quick else (20000, 3, 300)

    rows = []
    framed = framed_stream(frames)
    legacy = legacy_stream(frames // 2)
    for name, cls, data in (("framed", P.FramedParser, framed), ("legacy", LegacyParser, legacy)):
        for chunk in (64, None):
            rate, messages = throughput(cls, data, chunk, repeats)
            rows.append((f"parse {name}, {'64-byte chunks' if chunk else 'one piece'}",
                         f"{rate / 1e6:.2f} MB/s", f"{rate / LINE_9600:,.0f}× 9600 baud",
                         f"{rate / LINE_115200:,.0f}× 115200 baud", f"{messages} messages"))  # fmt: skip

    rows.append(legacy_recovery(20 if args.quick else 100))

    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    url = serve_url(sim, "bench")
    with ArmDriver(url, fast_settings()) as driver:
        rtt = round_trips(driver, trips)
    close_url(url)
    rows.append(("round trip, simulator in process", *_percentiles(rtt)))

    with tempfile.TemporaryDirectory() as tmp:
        sim = ArmSimulator("framed", reboot_delay_s=0.0)
        with PtyServer(sim, Path(tmp) / "tty") as server, ArmDriver(server.path, fast_settings()) as driver:
            rtt = round_trips(driver, trips)
        rows.append(("round trip, simulator on a pty", *_percentiles(rtt)))

        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from support.simavr import requirements_missing, run_firmware

        missing = requirements_missing()
        if missing:
            rows.append(("round trip, firmware in simavr", f"skipped: {missing}", "", "", ""))
        else:
            with run_firmware(Path(tmp) / "ibis.pty") as firmware:
                with ArmDriver(str(firmware.pty_path), fast_settings()) as driver:
                    rtt = round_trips(driver, trips)
            rows.append(("round trip, firmware in simavr", *_percentiles(rtt)))

    widths = [max(len(str(r[i])) for r in rows) for i in range(5)]
    print(" | ".join("what value ratio ratio note".split()[i].ljust(widths[i]) for i in range(5)))
    print("-+-".join("-" * w for w in widths))
    for row in rows:
        print(" | ".join(str(c).ljust(w) for c, w in zip(row, widths)))
    return 0


def _percentiles(rtt_ms: np.ndarray) -> tuple[str, str, str, str]:
    p50, p99 = np.percentile(rtt_ms, [50, 99])
    # baseline: the time a 20-byte move frame and a 22-byte ack take on the 115200-baud line
    wire_ms = (20 + 22) / LINE_115200 * 1000
    return (f"p50 {p50:.2f} ms", f"p99 {p99:.2f} ms", f"p50 = {p50 / wire_ms:.1f}× wire time",
            f"{len(rtt_ms)} moves")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
