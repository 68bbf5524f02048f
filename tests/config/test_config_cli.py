"""``ravencam config show | write | keys``, in-process with typer's CliRunner."""

from __future__ import annotations

import json
import tomllib

from typer.testing import CliRunner
from zed_files import zed_conf_text

from ravencam.cli import app
from ravencam.config import Settings, load_settings
from ravencam.config.loader import describe_keys, keys_markdown

runner = CliRunner()


def run(*args, env=None):
    return runner.invoke(app, list(args), env=env)


def test_show_prints_every_key_with_its_source(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('preset = "paper"\n[camera]\nfx = 650.0\n')
    res = run(
        "config",
        "show",
        "--config",
        str(path),
        "--set",
        "control.ring=0.4",
        env={"RAVENCAM_CONTROL__BAND": "0.2"},
    )
    assert res.exit_code == 0, res.output
    lines = {
        line.split(" = ")[0].removeprefix("# ").split(" (unset)")[0]: line for line in res.stdout.splitlines()
    }
    assert set(lines) == {info.key for info in describe_keys()}
    unset = [info.key for info in describe_keys() if info.default is None]
    for key in unset:  # shown as a TOML comment: TOML has no null
        assert lines[key].startswith(f"# {key} (unset)") and lines[key].endswith("# default")
    assert lines["control.ring"].endswith("# flag") and "0.4" in lines["control.ring"]
    assert lines["control.band"].endswith("# env:RAVENCAM_CONTROL__BAND")
    assert lines["camera.fx"].endswith(f"# file:{path}") and "650.0" in lines["camera.fx"]
    assert lines["control.projection"].endswith("# preset:paper")
    assert lines["camera.width"].endswith("# default")


def test_show_output_is_toml_that_loads_back_to_the_same_settings(tmp_path):
    res = run(
        "config",
        "show",
        "-s",
        "preset=paper",
        "-s",
        "class_weights.red_block=2",
        "-s",
        "mount.translation_mm=[1, 2, 3]",
    )
    assert res.exit_code == 0, res.output
    path = tmp_path / "shown.toml"
    path.write_text(res.stdout)
    expected = load_settings(
        env={}, flags={"preset": "paper", "class_weights.red_block": 2, "mount.translation_mm": [1, 2, 3]}
    ).settings
    assert Settings.model_validate(tomllib.loads(res.stdout)) == expected
    assert load_settings(path, env={}).settings == expected


def test_show_json():
    res = run("config", "show", "--json", "--set", "pairing.strategy=paper")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["config_file"] is None
    assert out["settings"]["pairing"]["strategy"] == "paper"
    assert out["sources"]["pairing.strategy"] == "flag" and out["sources"]["control.ring"] == "default"


def test_show_finds_ravencam_toml_in_the_working_directory(tmp_path):
    (tmp_path / "ravencam.toml").write_text("[control]\nring = 0.33\n")
    res = run("config", "show", "--json")
    out = json.loads(res.stdout)
    assert out["config_file"] == "ravencam.toml" and out["settings"]["control"]["ring"] == 0.33


def test_show_errors_are_one_line_with_exit_code_2(tmp_path):
    cases = [
        (
            ["--set", "control.ring=-1"],
            "error: invalid settings: control.ring = -1 from flag: input should be "
            "greater than 0; allowed: float > 0",
        ),
        (["--set", "control.ring"], "error: --set 'control.ring': expected KEY=VALUE, e.g. control.ring=0.4"),
        (
            ["--set", "contrl.ring=1"],
            "error: unknown setting 'contrl.ring' from flag: the top level has no key "
            "'contrl'; allowed keys there: preset, camera",
        ),
        (
            ["--config", str(tmp_path / "none.toml")],
            f"error: config file not found: {tmp_path / 'none.toml'}",
        ),
    ]
    for args, message in cases:
        res = run("config", "show", *args)
        assert res.exit_code == 2, (args, res.output)
        assert res.stderr.startswith(message), res.stderr
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_show_error_from_the_environment():
    res = run("config", "show", env={"RAVENCAM_PAIRING__STRATEGY": "greedy"})
    assert res.exit_code == 2
    assert res.stderr.strip() == (
        "error: invalid settings: pairing.strategy = 'greedy' from env:RAVENCAM_PAIRING__STRATEGY: "
        "input should be 'optimal' or 'paper'; allowed: one of 'optimal', 'paper'"
    )


def test_write_effective_and_defaults(tmp_path):
    effective = tmp_path / "effective.toml"
    res = run("config", "write", str(effective), "--set", "preset=paper", "--set", "control.ring=0.45")
    assert res.exit_code == 0, res.output
    assert res.stdout.strip() == f"wrote {effective}"
    loaded = load_settings(effective, env={})
    assert loaded.settings == load_settings(env={}, flags={"preset": "paper", "control.ring": 0.45}).settings
    defaults = tmp_path / "defaults.toml"
    res = run("config", "write", str(defaults), "--defaults", env={"RAVENCAM_CONTROL__RING": "0.3"})
    assert res.exit_code == 0, res.output
    assert load_settings(defaults, env={}).settings == Settings()


def test_write_refuses_to_overwrite_without_force(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text("# mine\n")
    res = run("config", "write", str(path))
    assert res.exit_code == 2
    assert (
        res.stderr.strip()
        == f"error: the config file '{path}' exists already; pass --overwrite to replace it"
    )
    assert path.read_text() == "# mine\n"
    res = run("config", "write", str(path), "--force")
    assert res.exit_code == 0 and load_settings(path, env={}).settings == Settings()


def test_write_defaults_takes_no_overrides(tmp_path):
    res = run("config", "write", str(tmp_path / "d.toml"), "--defaults", "--set", "control.ring=0.4")
    assert res.exit_code == 2
    assert (
        res.stderr.strip() == "error: --defaults writes the built-in defaults; it takes no --config or --set"
    )


def test_write_into_a_missing_directory(tmp_path):
    res = run("config", "write", str(tmp_path / "no" / "d.toml"))
    assert res.exit_code == 2 and res.stderr.startswith("error: cannot write the config file ")


def test_keys_lists_every_key_and_the_markdown_table():
    res = run("config", "keys")
    assert res.exit_code == 0
    for info in describe_keys():
        assert f"{info.key}  [{info.allowed}]" in res.stdout
    res = run("config", "keys", "--markdown")
    assert res.exit_code == 0 and res.stdout == keys_markdown()


def test_config_without_a_subcommand_shows_help():
    res = run("config")
    assert "show" in res.output and "write" in res.output and "keys" in res.output


def test_camera_prints_the_rectified_model_of_a_zed_file(tmp_path):
    from ravencam.config import load_zed_conf
    from ravencam.sources import Rectifier

    conf = tmp_path / "SN5.conf"
    conf.write_text(zed_conf_text())
    res = run("config", "camera", str(conf), "--resolution", "VGA")
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith(f"# rectified from {conf} (VGA, alpha 0.0)\n[camera]\n")
    toml_file = tmp_path / "ravencam.toml"
    toml_file.write_text(res.stdout)
    loaded = load_settings(toml_file, env={}).settings.camera
    assert loaded == Rectifier(load_zed_conf(conf, "VGA")).camera
    assert (loaded.width, loaded.height) == (672, 376) and loaded.fx == loaded.fy


def test_camera_errors(tmp_path):
    res = run("config", "camera", str(tmp_path / "SN9.conf"))
    assert (
        res.exit_code == 2
        and res.stderr.strip() == f"error: calibration file not found: {tmp_path / 'SN9.conf'}"
    )
    conf = tmp_path / "SN5.conf"
    conf.write_text("[STEREO]\nBaseline=63\n")
    res = run("config", "camera", str(conf), "-r", "8K")
    assert res.exit_code == 2 and res.stderr.startswith("error: unknown ZED resolution '8K'; known: 2K")
    res = run("config", "camera", str(conf))
    assert res.exit_code == 2 and "missing section [LEFT_CAM_HD]" in res.stderr
