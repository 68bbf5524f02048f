"""``ravencam arm status|jog|log|sim``: talk to the IBIS camera arm, or simulate one."""

from __future__ import annotations

import json
import time
from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer

from ravencam.cli.app import app, fail

__all__ = ["arm_app"]

arm_app = typer.Typer(
    help="The IBIS camera arm: status, jog, telemetry log, simulator.",
    no_args_is_help=True,
)
app.add_typer(arm_app, name="arm")

_MOVES = {"in": "I", "out": "O", "up": "U", "down": "D", "left": "L", "right": "R"}


class Protocol(str, Enum):
    framed = "framed"
    legacy = "legacy"


_PORT = typer.Option(..., "--port", "-p", help="serial device or pyserial URL, e.g. /dev/ttyACM0")
_PROTOCOL = typer.Option(Protocol.framed, "--protocol", help="framed: ravencam firmware; legacy: original")
_TIMEOUT = typer.Option(4.0, "--timeout", min=0.05, help="seconds to wait for the arm after opening")


def _driver(port: str, protocol: Protocol, timeout_s: float, **kwargs):
    from ravencam.config.arm import ArmSettings
    from ravencam.ibis.driver import ArmDriver

    settings = ArmSettings(port=port, protocol=protocol.value, open_timeout_s=timeout_s)
    return ArmDriver(port, settings, **kwargs)


def _state_json(driver) -> dict:
    from ravencam.ibis.protocol import PEDAL_NAMES, limit_names

    state = driver.wait_for_state(timeout_s=driver.settings.open_timeout_s)
    out: dict = {
        "port": driver.port,
        "protocol": driver.protocol,
        "firmware": driver.boot.firmware if driver.boot else
        ("original IBIS" if driver.protocol == "legacy" else None),
        "age_s": round(driver.state_age_s() or 0.0, 3),
        "firmware_ms": state.firmware_ms,
        "pose": state.pose.to_json(),
        "limits": limit_names(state.limits),
        "pedals": [name for i, name in enumerate(PEDAL_NAMES) if state.pedals >> i & 1],
    }
    if state.joints is not None:
        j = state.joints
        out["joints"] = {
            "base_rad": j.base_rad, "bottom_rad": j.bottom_rad, "top_rad": j.top_rad,
            "actuator_pos": j.actuator_pos, "z_in": j.z_in,
        }  # fmt: skip
        if driver.protocol == "legacy":
            out["joints_source"] = "dead reckoning"
    out["counters"] = driver.link_counters()
    return out


@arm_app.command("status")
def status(
    port: str = _PORT,
    protocol: Protocol = _PROTOCOL,
    timeout: float = _TIMEOUT,
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Connect, wait for the arm's state and print it: joints, camera pose, limits, link counters."""
    with _driver(port, protocol, timeout) as driver:
        info = _state_json(driver)
    if as_json:
        typer.echo(json.dumps(info))
        return
    pose = info["pose"]
    typer.echo(f"arm on {info['port']} ({info['protocol']}, firmware {info['firmware'] or 'unknown'})")
    if "joints" in info:
        j = info["joints"]
        source = f" ({info['joints_source']})" if "joints_source" in info else ""
        typer.echo(
            f"joints{source}: base {j['base_rad']:.4f} rad, bottom {j['bottom_rad']:.4f} rad, "
            f"top {j['top_rad']:.4f} rad, actuator {j['actuator_pos']} (z {j['z_in']:.4f} in)"
        )
    c, n = pose["position_mm"], pose["optical_axis"]
    typer.echo(f"camera: ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm looking ({n[0]:.4f}, {n[1]:.4f}, {n[2]:.4f})")
    typer.echo(f"limits: {', '.join(info['limits']) or 'none'}; pedals: {', '.join(info['pedals']) or 'none'}")
    k = info["counters"]
    typer.echo(
        f"link: {k['bytes_in']} bytes in, {k['messages']} messages, {k['parse_errors']} parse errors, "
        f"{k['crc_errors']} CRC failures, {k['seq_gaps']} sequence gaps; state age {info['age_s']:.3f} s"
    )


def _parse_moves(tokens: list[str]) -> list[tuple[str, int]]:
    moves = []
    for token in tokens:
        name, _, count = token.partition(":")
        letter = _MOVES.get(name.lower(), name.upper() if len(name) == 1 else None)
        if letter not in set(_MOVES.values()):
            fail(
                f"unknown move {token!r}: use I O U D L R or in out up down left right, "
                "optionally with a step count (in:3)"
            )
        try:
            steps = int(count) if count else 1
        except ValueError:
            fail(f"step count {count!r} of {token!r} is not an integer")
        if not 1 <= steps <= 100:
            fail(f"step count {steps} of {token!r} is outside 1…100")
        moves.append((letter, steps))
    return moves


@arm_app.command("jog")
def jog(
    moves: List[str] = typer.Argument(..., help="moves: I O U D L R or in/out/up/down/left/right[:steps]"),
    port: str = _PORT,
    protocol: Protocol = _PROTOCOL,
    timeout: float = _TIMEOUT,
    dry_run: bool = typer.Option(False, "--dry-run", help="check and print what would be sent; send nothing"),
) -> None:
    """Move the camera, one move after the other, each acknowledged (framed) before the next."""
    from ravencam.ibis.driver import MOVE_NAMES

    parsed = _parse_moves(moves)
    with _driver(port, protocol, timeout, dry_run=dry_run) as driver:
        driver.wait_for_state(timeout_s=timeout)
        gap_s = 1.0 / driver.settings.max_command_rate_hz
        for i, (letter, steps) in enumerate(parsed):
            if i:
                time.sleep(gap_s)  # the CLI paces itself to the driver's command-rate limit (real time)
            ack = driver.jog(letter, steps)
            what = f"{MOVE_NAMES[letter]} ×{steps}"
            if dry_run:
                typer.echo(f"dry run: {what} would be sent")
            elif ack is None:
                typer.echo(f"{what}: sent")
            else:
                typer.echo(f"{what}: {ack.status}, {ack.steps_done} step{'s' if ack.steps_done != 1 else ''}")
        if not dry_run and driver.protocol == "legacy":
            # The original takes one queued byte per loop: stay until telemetry confirmed them all.
            driver.wait_idle(timeout_s=1.0 + 0.3 * sum(steps for _, steps in parsed))


@arm_app.command("log")
def log_cmd(
    port: str = _PORT,
    out: Path = typer.Option(..., "--out", "-o", help="JSONL file to append to"),
    protocol: Protocol = _PROTOCOL,
    timeout: float = _TIMEOUT,
    duration: Optional[float] = typer.Option(None, "--duration", min=0, help="stop after this many s"),
) -> None:
    """Log every message of the arm to a JSONL file until Ctrl-C, printing live link counters."""
    from ravencam.ibis.telemetry_log import TelemetryLog

    telemetry = TelemetryLog(out)
    started = time.monotonic()
    try:
        with _driver(port, protocol, timeout, log=telemetry) as driver:
            typer.echo(f"logging {port} to {out} (Ctrl-C to stop)", err=True)
            try:
                while duration is None or time.monotonic() - started < duration:
                    time.sleep(0.5)
                    k = driver.link_counters()
                    typer.echo(
                        f"\r{telemetry.lines} lines, {k['messages']} messages, {k['parse_errors']} parse "
                        f"errors, {k['crc_errors']} CRC, {k['reconnects']} reconnects, link "
                        f"{'up' if driver.link_up else 'DOWN'}   ",
                        nl=False,
                        err=True,
                    )
            except KeyboardInterrupt:
                pass
    finally:
        telemetry.close()
    typer.echo(f"\n{telemetry.lines} lines written to {out}", err=True)


@arm_app.command("sim")
def sim_cmd(
    protocol: Protocol = _PROTOCOL,
    link: Path = typer.Option(Path("/tmp/ravencam-ibis-sim/ttyIBIS"), "--link", help="stable port path"),
    reboot_delay: float = typer.Option(1.5, "--reboot-delay", min=0, help="boot silence, s"),
    duration: Optional[float] = typer.Option(None, "--duration", min=0, help="stop after this many s"),
) -> None:
    """Start a simulated IBIS arm on a pseudo-terminal and print its port path (Ctrl-C to stop)."""
    from ravencam.ibis.sim import ArmSimulator, PtyServer

    sim = ArmSimulator(protocol.value, reboot_delay_s=reboot_delay)
    try:
        server = PtyServer(sim, link)
        server.start()
    except OSError as err:
        fail(f"cannot create the simulated port at {str(link)!r}: {err.strerror}")
    typer.echo(server.path)
    baud = 9600 if protocol is Protocol.legacy else 115200
    typer.echo(f"simulated {protocol.value} IBIS arm at {server.path} ({baud} baud); Ctrl-C to stop", err=True)
    started = time.monotonic()
    try:
        while duration is None or time.monotonic() - started < duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
