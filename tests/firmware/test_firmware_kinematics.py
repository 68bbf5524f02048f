"""The firmware's kinematics (host build) against the shared vectors and the original's formulas."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest

VECTORS = Path(__file__).resolve().parents[2] / "firmware" / "vectors" / "ibis_kinematics.json"
ALL_LIMITS = 0xFF


def load_vectors() -> dict:
    return json.loads(VECTORS.read_text())


def assert_close(actual, expected, path: str, tol: float = 1e-9) -> None:
    if isinstance(expected, dict):
        assert actual.keys() == expected.keys(), path
        for key in expected:
            assert_close(actual[key], expected[key], f"{path}.{key}", tol)
    elif isinstance(expected, list):
        assert len(actual) == len(expected), path
        for i, (a, e) in enumerate(zip(actual, expected)):
            assert_close(a, e, f"{path}[{i}]", tol)
    elif isinstance(expected, float):
        assert actual == pytest.approx(expected, abs=tol), path
    else:
        assert actual == expected, path


def forward_from_issue(base_rad: float, bottom_rad: float, top_rad: float, pos: int) -> dict:
    """The original IBIS forward kinematics, transcribed independently from its formulas."""
    z = 0.055 * pos - 2.4761
    lower = bottom_rad - 0.105
    lower_end = (7.8125 * math.cos(lower), 7.8125 * math.sin(lower))
    r_upper = math.sqrt(1.5**2 + (9.25 + z) ** 2)
    upper = math.pi / 2 - math.atan((9.25 + z) / 1.5) + top_rad - math.pi + lower
    upper_end = (lower_end[0] + r_upper * math.cos(upper), lower_end[1] + r_upper * math.sin(upper))
    cam = math.atan(1.5 / (9.25 + z))
    sight = (math.cos(-upper + cam), -math.sin(-upper + cam))
    point = (upper_end[0] + sight[0], upper_end[1] + sight[1])
    pan = base_rad - math.pi / 2
    return {
        "z_in": z,
        "upper_end_in": upper_end,
        "camera_point_in": point,
        "sight_plane": sight,
        "camera_point_mm": (
            25.4 * point[0] * math.cos(pan),
            25.4 * point[1],
            -25.4 * point[0] * math.sin(pan),
        ),
        "sight_vector": (sight[0] * math.cos(pan), sight[1], -sight[0] * math.sin(pan)),
    }


def test_checked_in_vectors_match_the_firmware_kinematics(host_tool):
    generated = subprocess.run([host_tool, "vectors"], capture_output=True, text=True, check=True)
    assert_close(json.loads(generated.stdout), load_vectors(), "vectors")


def test_forward_vectors_match_the_original_formulas():
    vectors = load_vectors()
    cases = vectors["forward"] + [s for seq in vectors["sequences"] for s in seq["steps"]]
    assert len(cases) > 300
    for case in cases:
        j = case["joints"]
        expected = forward_from_issue(j["base_rad"], j["bottom_rad"], j["top_rad"], j["actuator_pos"])
        for key, value in expected.items():
            assert case[key] == pytest.approx(value, abs=1e-9), key
        assert math.hypot(*case["sight_vector"]) == pytest.approx(1.0, abs=1e-12)


def test_sequences_clamp_at_every_limit_and_stay_within_them():
    seen = 0
    for seq in load_vectors()["sequences"]:
        for s in seq["steps"]:
            seen |= s["clamps"]
            j = s["joints"]
            assert 0.17 <= j["base_rad"] <= 2.97 and 0.17 <= j["bottom_rad"] <= 2.97
            assert 0.17 <= j["top_rad"] <= 2.97 and 40 <= j["actuator_pos"] <= 145
    assert seen & ALL_LIMITS == ALL_LIMITS


def test_each_step_moves_as_the_original_firmware():
    """Bottom servo +-0.02 rad per zoom/tilt step, base +-0.02 per pan step; the inverse kinematics
    puts the upper-arm end within the actuator's quantisation (0.055 in) of its target."""
    bottom_delta = {"I": -0.02, "O": 0.02, "U": 0.02, "D": -0.02, "L": 0.0, "R": 0.0}
    base_delta = {"L": 0.02, "R": -0.02}
    target_delta = {"I": (0.25, 0), "O": (-0.25, 0), "U": (0, 0.25), "D": (0, -0.25)}
    vectors = load_vectors()
    for seq in vectors["sequences"]:
        before = {"joints": vectors["start"], **forward_from_issue(*vectors["start"].values())}
        for s in seq["steps"]:
            move, j, clamps = s["move"], s["joints"], s["clamps"]
            if clamps & 0x100:
                assert j == before["joints"]
            if not clamps & 0x0F:
                assert j["bottom_rad"] == pytest.approx(before["joints"]["bottom_rad"] + bottom_delta[move])
                assert j["base_rad"] == pytest.approx(before["joints"]["base_rad"] + base_delta.get(move, 0))
            if move in target_delta and not clamps:
                dx, dy = target_delta[move]
                target = (before["upper_end_in"][0] + dx, before["upper_end_in"][1] + dy)
                assert math.dist(target, s["upper_end_in"]) < 0.055 * 1.01 + 1e-9
            before = s
