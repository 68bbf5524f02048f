"""Issue 13, item 3: ``ravencam arm status|jog|log`` read the settings as ``drive`` does (ravencam.toml,
--config, $RAVENCAM_CONFIG, RAVENCAM_*, --set), and ``arm.port`` when --port is not given."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.ibis.sim import ArmSimulator, PtyServer

runner = CliRunner()


@pytest.fixture
def legacy_pty(tmp_path):
    sim = ArmSimulator("legacy", reboot_delay_s=0.0, period_s=0.05)
    with PtyServer(sim, tmp_path / "ttyLegacy") as server:
        yield sim, server.path


@pytest.fixture
def framed_pty(tmp_path):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    with PtyServer(sim, tmp_path / "ttyIBIS") as server:
        yield sim, server.path


def invoke(*args: str, env: dict | None = None):
    return runner.invoke(app, ["arm", *args], env=env)


def test_arm_protocol_legacy_in_ravencam_toml_is_honoured(legacy_pty, tmp_path, monkeypatch):
    _, port = legacy_pty
    (tmp_path / "ravencam.toml").write_text(f'[arm]\nprotocol = "legacy"\nport = "{port}"\n')
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RAVENCAM_CONFIG", raising=False)
    result = invoke("status", "--json")  # neither --port nor --protocol: both from the file
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["protocol"] == "legacy" and info["port"] == port


def test_config_from_the_environment_variable_and_the_config_flag(legacy_pty, tmp_path):
    sim, port = legacy_pty
    config = tmp_path / "arm.toml"
    config.write_text('[arm]\nprotocol = "legacy"\n')
    for args, env in ((["--config", str(config)], {}), ([], {"RAVENCAM_CONFIG": str(config)})):
        result = invoke("jog", "R", "--port", port, *args, env=env)
        assert result.exit_code == 0, result.output
        assert result.output.splitlines() == ["pan right ×1: sent"]
    assert sim.executed == ["R", "R"]


def test_a_tighter_servo_limit_in_the_environment_is_quoted_in_the_refusal(framed_pty):
    sim, port = framed_pty
    env = {"RAVENCAM_ARM__GEOMETRY__SERVO_MIN_RAD": "1.5"}
    result = invoke("jog", "right:10", "--port", port, env=env)
    assert result.exit_code == 2
    assert "pan right ×10 refused: it would clamp at base_min" in result.output
    assert "servos 1.5…2.97 rad" in result.output and "arm.geometry.servo_min_rad" in result.output
    assert sim.executed == []


def test_set_flags_override_and_arm_port_is_used_without_port(framed_pty):
    sim, port = framed_pty
    result = invoke("jog", "L", "--set", f"arm.port={port}")
    assert result.exit_code == 0, result.output
    assert sim.executed == ["L"]


def test_no_port_anywhere_is_one_sentence_naming_the_ways_to_give_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("status", env={"RAVENCAM_CONFIG": "", "RAVENCAM_ARM__PORT": ""})
    assert result.exit_code == 2
    assert "error: no arm port: give --port PATH, or set arm.port" in result.output
    assert "RAVENCAM_ARM__PORT=PATH" in result.output and result.output.count("\n") == 1


def test_a_bad_setting_is_one_sentence(framed_pty):
    _, port = framed_pty
    result = invoke("status", "--port", port, "--set", "arm.protocol=serial")
    assert result.exit_code == 2 and "arm.protocol" in result.output and result.output.count("\n") == 1
