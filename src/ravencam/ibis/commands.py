"""What the ``ravencam arm`` commands do, as library functions (the CLI only parses and prints).

Settings come through the same path as every command (:func:`ravencam.config.loader.settings_from_options`:
defaults < preset < ``ravencam.toml`` / ``--config`` / ``$RAVENCAM_CONFIG`` < ``RAVENCAM_*`` < ``--set``), then
the command's own flags (``--port``, ``--protocol``, ``--timeout``) on top.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

from ravencam.config.arm import ArmSettings
from ravencam.config.loader import env_name, settings_from_options
from ravencam.errors import ArmValueError, ConfigError
from ravencam.ibis.protocol import MAX_STEPS, PEDAL_NAMES, limit_names
from ravencam.moves import LETTER_OF, MOVES, NAME_OF

__all__ = ["arm_settings", "parse_moves", "status_info", "describe_move", "NAME_OF"]


def arm_settings(
    config: str | os.PathLike | None,
    assignments: Iterable[str] = (),
    *,
    port: str | None = None,
    protocol: str | None = None,
    timeout_s: float | None = None,
) -> ArmSettings:
    """The ``[arm]`` settings of the configuration, with the command's flags on top.

    Raises:
        ConfigError: a bad setting, or no port (neither ``--port`` nor ``arm.port``).
    """
    settings, _ = settings_from_options(config, assignments)
    update: dict[str, Any] = {}
    if port is not None:
        update["port"] = port
    if protocol is not None:
        update["protocol"] = protocol
    if timeout_s is not None:
        update["open_timeout_s"] = timeout_s
    arm = ArmSettings.model_validate({**settings.arm.model_dump(), **update})
    if not arm.port:
        raise ConfigError(
            f"no arm port: give --port PATH, or set arm.port ([arm] port in ravencam.toml, "
            f"{env_name('arm.port')}=PATH, or --set arm.port=PATH)"
        )
    return arm


def parse_moves(tokens: Iterable[str]) -> list[tuple[str, int]]:
    """``["in:3", "L"]`` → ``[("I", 3), ("L", 1)]``: a letter or a word of :mod:`ravencam.moves`,
    optionally ``:steps``.

    Raises:
        ArmValueError: an unknown move, or a step count that is not an integer in 1…100.
    """
    moves = []
    for token in tokens:
        name, _, count = token.partition(":")
        letter = LETTER_OF.get(name.lower(), name.upper() if len(name) == 1 else None)
        if letter is None or letter not in MOVES:
            raise ArmValueError(
                f"unknown move {token!r}: use {' '.join(MOVES)} or {' '.join(LETTER_OF)}, "
                "optionally with a step count (in:3)"
            )
        try:
            steps = int(count) if count else 1
        except ValueError:
            raise ArmValueError(f"step count {count!r} of {token!r} is not an integer") from None
        if not 1 <= steps <= MAX_STEPS:
            raise ArmValueError(f"step count {steps} of {token!r} is outside 1…{MAX_STEPS}")
        moves.append((letter, steps))
    return moves


def describe_move(letter: str, steps: int, ack) -> str:
    """``zoom in ×2: DONE, 2 steps`` (framed), ``… : sent`` (legacy)."""
    what = f"{NAME_OF[letter]} ×{steps}"
    if ack is None:
        return f"{what}: sent"
    return f"{what}: {ack.status}, {ack.steps_done} step{'s' if ack.steps_done != 1 else ''}"


def status_info(driver) -> dict[str, Any]:
    """The arm's state as one JSON-ready object: firmware, age, pose, limits, pedals, joints, counters."""
    state = driver.wait_for_state(timeout_s=driver.settings.open_timeout_s)
    link = driver.link
    out: dict[str, Any] = {
        "port": driver.port,
        "protocol": driver.protocol,
        "firmware": link.firmware_name,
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
        if link.joints_source is not None:
            out["joints_source"] = link.joints_source
    out["counters"] = driver.link_counters()
    return out
