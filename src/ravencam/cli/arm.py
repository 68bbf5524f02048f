"""``ravencam arm status|jog|log|sim``: talk to the IBIS camera arm, or simulate one.

Settings as every command: ``--config`` / ``$RAVENCAM_CONFIG`` / ``./ravencam.toml``, ``RAVENCAM_*`` and
``--set``; ``--port``, ``--protocol`` and ``--timeout`` override ``arm.port``, ``arm.protocol`` and
``arm.open_timeout_s``. The work is in :mod:`ravencam.ibis.commands`.
"""

from __future__ import annotations

import json
import time
from enum import StrEnum
from pathlib import Path

import typer

from ravencam.cli.app import app, fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP

__all__ = ["arm_app"]

arm_app = typer.Typer(
    help="The IBIS camera arm: status, jog, telemetry log, simulator.",
    no_args_is_help=True,
)
app.add_typer(arm_app, name="arm")


class Protocol(StrEnum):
    framed = "framed"
    legacy = "legacy"


_PORT = typer.Option(
    None, "--port", "-p", help="serial device or pyserial URL, e.g. /dev/ttyACM0 (default: arm.port)"
)
_PROTOCOL = typer.Option(
    None, "--protocol", help="framed: ravencam firmware; legacy: original (default: arm.protocol, framed)"
)
_TIMEOUT = typer.Option(
    None,
    "--timeout",
    min=0.05,
    help="seconds to wait for the arm after opening (default: arm.open_timeout_s, 4)",
)
_CONFIG = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP)
_SET = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP)


def _driver(port, protocol, timeout, config, set_, **kwargs):
    from ravencam.ibis.commands import arm_settings
    from ravencam.ibis.driver import ArmDriver

    settings = arm_settings(
        config, set_ or (), port=port, protocol=protocol.value if protocol else None, timeout_s=timeout
    )
    return ArmDriver(settings.port, settings, **kwargs)


@arm_app.command("status")
def status(
    port: str | None = _PORT,
    protocol: Protocol | None = _PROTOCOL,
    timeout: float | None = _TIMEOUT,
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    config: Path | None = _CONFIG,
    set_: list[str] | None = _SET,
) -> None:
    """Connect, wait for the arm's state and print it: joints, camera pose, limits, link counters."""
    from ravencam.ibis.commands import status_info

    with _driver(port, protocol, timeout, config, set_) as driver:
        info = status_info(driver)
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
    typer.echo(
        f"camera: ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm looking ({n[0]:.4f}, {n[1]:.4f}, {n[2]:.4f})"
    )
    typer.echo(
        f"limits: {', '.join(info['limits']) or 'none'}; pedals: {', '.join(info['pedals']) or 'none'}"
    )
    k = info["counters"]
    typer.echo(
        f"link: {k['bytes_in']} bytes in, {k['messages']} messages, {k['parse_errors']} parse errors, "
        f"{k['crc_errors']} CRC failures, {k['seq_gaps']} sequence gaps; state age {info['age_s']:.3f} s"
    )


@arm_app.command("jog")
def jog(
    moves: list[str] = typer.Argument(..., help="moves: I O U D L R or in/out/up/down/left/right[:steps]"),
    port: str | None = _PORT,
    protocol: Protocol | None = _PROTOCOL,
    timeout: float | None = _TIMEOUT,
    dry_run: bool = typer.Option(False, "--dry-run", help="check and print what would be sent; send nothing"),
    config: Path | None = _CONFIG,
    set_: list[str] | None = _SET,
) -> None:
    """Move the camera, one move after the other, each acknowledged (framed) before the next."""
    from ravencam.ibis.commands import describe_move, parse_moves
    from ravencam.moves import NAME_OF

    parsed = parse_moves(moves)  # before opening the port: a typo moves nothing
    with _driver(port, protocol, timeout, config, set_, dry_run=dry_run) as driver:
        driver.wait_for_state(timeout_s=driver.settings.open_timeout_s)
        gap_s = 1.0 / driver.settings.max_command_rate_hz
        for i, (letter, steps) in enumerate(parsed):
            if i:
                time.sleep(gap_s)  # the CLI paces itself to the driver's command-rate limit (real time)
            ack = driver.jog(letter, steps)
            if dry_run:
                typer.echo(f"dry run: {NAME_OF[letter]} ×{steps} would be sent")
            else:
                typer.echo(describe_move(letter, steps, ack))
        if not dry_run:
            # Stay until telemetry confirmed every move (the original takes one queued byte per loop).
            driver.wait_idle(timeout_s=1.0 + 0.3 * sum(steps for _, steps in parsed))


@arm_app.command("log")
def log_cmd(
    port: str | None = _PORT,
    out: Path = typer.Option(..., "--out", "-o", help="JSONL file to append to"),
    protocol: Protocol | None = _PROTOCOL,
    timeout: float | None = _TIMEOUT,
    duration: float | None = typer.Option(None, "--duration", min=0, help="stop after this many s"),
    config: Path | None = _CONFIG,
    set_: list[str] | None = _SET,
) -> None:
    """Log every message of the arm to a JSONL file until Ctrl-C, printing live link counters."""
    from ravencam.ibis.telemetry_log import TelemetryLog

    driver = _driver(port, protocol, timeout, config, set_)  # settings checked before the file is opened
    telemetry = TelemetryLog(out)
    driver.telemetry_log = telemetry
    if telemetry.torn_line_ended:
        typer.echo(f"{out}: its last line was cut (a killed logger); appending on a fresh line", err=True)
    started = time.monotonic()
    try:
        with driver:
            typer.echo(f"logging {driver.port} to {out} (Ctrl-C to stop)", err=True)
            try:
                while duration is None or time.monotonic() - started < duration:
                    if telemetry.error is not None:
                        break
                    time.sleep(0.1)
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
    if telemetry.error is not None:
        fail(f"{telemetry.error}; logging stopped after {telemetry.lines} lines")
    typer.echo(f"\n{telemetry.lines} lines written to {out}", err=True)


@arm_app.command("sim")
def sim_cmd(
    protocol: Protocol = typer.Option(
        Protocol.framed, "--protocol", help="framed: ravencam firmware; legacy: original"
    ),
    link: Path = typer.Option(Path("/tmp/ravencam-ibis-sim/ttyIBIS"), "--link", help="stable port path"),
    reboot_delay: float = typer.Option(1.5, "--reboot-delay", min=0, help="boot silence, s"),
    duration: float | None = typer.Option(None, "--duration", min=0, help="stop after this many s"),
) -> None:
    """Start a simulated IBIS arm on a pseudo-terminal and print its port path (Ctrl-C to stop).

    A regular file at --link, or another live simulator's link, is never replaced."""
    from ravencam.config.arm import BAUD_BY_PROTOCOL
    from ravencam.errors import ArmLinkError
    from ravencam.ibis.sim import ArmSimulator, PtyServer

    sim = ArmSimulator(protocol.value, reboot_delay_s=reboot_delay)
    server = PtyServer(sim, link)
    try:
        server.start()
    except ArmLinkError:
        raise
    except OSError as err:
        fail(f"cannot create the simulated port at {str(link)!r}: {err.strerror}")
    typer.echo(server.path)
    typer.echo(
        f"simulated {protocol.value} IBIS arm at {server.path} ({BAUD_BY_PROTOCOL[protocol.value]} baud); "
        "Ctrl-C to stop",
        err=True,
    )
    started = time.monotonic()
    try:
        while duration is None or time.monotonic() - started < duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
