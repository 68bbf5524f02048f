"""Every float setting is finite, safety limits are bounded, input limits refuse in one sentence, and an
unknown RAVENCAM_* variable is a warning naming the closest one."""

from __future__ import annotations

import re
import warnings

import pytest
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.config import InputLimits, Settings, check_frame_size, load_settings
from ravencam.config.loader import describe_keys
from ravencam.errors import ConfigError, ConfigWarning, InputError

runner = CliRunner()


def _float_keys():
    """(key, a text spelling a non-finite value of its type) for every float-valued leaf key."""
    out = []
    for info in describe_keys():
        if info.allowed.startswith("float"):
            out.append((info.key, info.key))
        elif info.allowed.startswith("array of 3 floats"):
            out.append((info.key, info.key))
        elif info.allowed.startswith("table of float"):
            out.append((info.key, f"{info.key}.red_block"))
    return out


FLOAT_KEYS = _float_keys()


def test_the_float_keys_are_found():
    keys = {k for k, _ in FLOAT_KEYS}
    assert {"arm.stale_after_s", "control.ring", "camera.cx", "mount.translation_mm", "class_weights"} <= keys
    assert len(keys) > 50


@pytest.mark.parametrize("bad", ["inf", "-inf", "nan"])
@pytest.mark.parametrize("key, target", FLOAT_KEYS, ids=[k for k, _ in FLOAT_KEYS])
def test_every_float_setting_refuses_non_finite_values_naming_the_key(key, target, bad):
    info = next(i for i in describe_keys() if i.key == key)
    value = f"[0.0, 0.0, {bad}]" if info.allowed.startswith("array") else bad
    with pytest.raises(ConfigError) as err:
        load_settings(env={}, flags={target: value})
    message = str(err.value)
    assert f"{target} = " in message and "finite number" in message, message


def test_non_finite_values_from_a_file_and_the_environment(tmp_path):
    (tmp_path / "c.toml").write_text("[arm]\nstale_after_s = inf\n")
    with pytest.raises(
        ConfigError, match=r"arm.stale_after_s = inf in .*c.toml: input should be a finite number"
    ):
        load_settings(tmp_path / "c.toml", env={})
    with pytest.raises(
        ConfigError, match=r"camera.cx = nan from env:RAVENCAM_CAMERA__CX: input should be a finite number"
    ):
        load_settings(env={"RAVENCAM_CAMERA__CX": "nan"})


SAFETY_SECTIONS = ("arm.", "policy.", "control.", "pairing.", "limits.")
FACTS = "arm.geometry."  # the arm's dimensions: facts, finite but not limits


def test_every_numeric_safety_setting_has_an_upper_bound():
    unbounded = [
        i.key
        for i in describe_keys()
        if i.key.startswith(SAFETY_SECTIONS)
        and not i.key.startswith(FACTS)
        and re.match(r"(float|int)\b", i.allowed)
        and not re.search(r"[<≤]", i.allowed)
        and i.key != "arm.baud"
    ]
    assert unbounded == []


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("arm.stale_after_s", "6", "less than or equal to 5"),
        ("arm.max_command_rate_hz", "10000", "less than or equal to 1000"),
        ("arm.heartbeat_s", "0.2", "less than 0.2"),
        ("arm.open_timeout_s", "600", "less than or equal to 60"),
        ("control.ring", "3", "less than or equal to 2"),
        ("policy.max_command_rate_hz", "5000", "less than or equal to 1000"),
        ("policy.stale_after_s", "60", "less than or equal to 10"),
        ("pairing.max_detections_per_eye", "20000", "less than or equal to 10000"),
        ("limits.max_frame_megapixels", "1000", "less than or equal to 200"),
    ],
)
def test_safety_limits_above_their_range_are_refused(key, value, words):
    with pytest.raises(ConfigError, match=rf"{re.escape(key)} = {value} from flag: input should be {words}"):
        load_settings(env={}, flags={key: value})


def test_the_principal_point_lies_within_the_image():
    with pytest.raises(
        ConfigError, match=r"cx = 2000 must lie within the image, 0 to width = 1280; set: camera.cx"
    ):
        load_settings(env={}, flags={"camera.cx": "2000"})
    with pytest.raises(ConfigError, match=r"cy = -1 must lie within the image, 0 to height = 720"):
        load_settings(env={}, flags={"camera.cy": "-1"})
    assert load_settings(env={}, flags={"camera.cx": "1280"}).settings.camera.cx == 1280.0


def test_the_cli_refuses_set_inf_in_one_line():
    res = runner.invoke(app, ["config", "show", "--set", "arm.max_command_rate_hz=inf"])
    assert res.exit_code == 2
    assert re.fullmatch(
        r"error: invalid settings: arm.max_command_rate_hz = '?inf'? from flag: input should be a finite "
        r"number; allowed: float > 0 and ≤ 1000",
        res.output.strip(),
    ), res.output


# --- unknown RAVENCAM_* variables ---------------------------------------------------------------------


def test_an_unknown_variable_warns_naming_the_closest_key():
    with pytest.warns(ConfigWarning) as caught:
        loaded = load_settings(env={"RAVENCAM_PRESTE": "paper"})
    assert loaded.settings.preset == "default"
    assert [str(w.message) for w in caught] == [
        "RAVENCAM_PRESTE is not a ravencam setting and is ignored; did you mean RAVENCAM_PRESET?"
    ]
    with pytest.warns(ConfigWarning, match=r"RAVENCAM_CONTROL_RING .* did you mean RAVENCAM_CONTROL__RING\?"):
        load_settings(env={"RAVENCAM_CONTROL_RING": "0.4"})
    with pytest.warns(
        ConfigWarning,
        match=r"RAVENCAM_XYZZY_QUUX is not a ravencam setting and is ignored; "
        r"settings are RAVENCAM_<SECTION>__<KEY>",
    ):
        load_settings(env={"RAVENCAM_XYZZY_QUUX": "1"})


def test_known_variables_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_settings(
            env={"RAVENCAM_PRESET": "paper", "RAVENCAM_CONFIG": "", "RAVENCAM_CONTROL__RING": "0.4"}
        )


def test_the_cli_prints_the_warning_as_one_line(monkeypatch):
    monkeypatch.setenv("RAVENCAM_PRESTE", "paper")
    res = runner.invoke(app, ["config", "show", "--json"])
    assert res.exit_code == 0
    warnings_ = [line for line in res.output.splitlines() if line.startswith("warning:")]
    assert warnings_ == [
        "warning: RAVENCAM_PRESTE is not a ravencam setting and is ignored; did you mean RAVENCAM_PRESET?"
    ]
    assert "Warning" not in res.output.replace("warning:", "")


# --- frame size ---------------------------------------------------------------------------------------


def test_check_frame_size_refuses_a_huge_frame_in_one_sentence():
    check_frame_size(4416, 1242)  # a ZED 2K side-by-side frame
    with pytest.raises(InputError) as err:
        check_frame_size(8000, 8000, Settings().limits, what="left.png")
    assert str(err.value) == (
        "left.png: the image is 8000×8000 px (64.0 MP), more than limits.max_frame_megapixels = 20 allows; "
        "scale it down or raise the setting"
    )
    check_frame_size(8000, 8000, InputLimits(max_frame_megapixels=64))
    check_frame_size(8000, 8000, 64.0)
    with pytest.raises(InputError, match=r"x.png: the image is 0×10 px, an empty image"):
        check_frame_size(0, 10, what="x.png")


def test_the_frame_limit_is_a_setting():
    settings = load_settings(env={"RAVENCAM_LIMITS__MAX_FRAME_MEGAPIXELS": "100"}).settings
    check_frame_size(8000, 8000, settings.limits)


def test_a_size_without_a_principal_point_centres_it():
    from ravencam.config import StereoCamera

    camera = StereoCamera(width=320, height=180)
    assert (camera.cx, camera.cy) == (160.0, 90.0)
    settings = load_settings(env={}, flags={"camera.width": "320", "camera.height": "240"}).settings
    assert (settings.camera.cx, settings.camera.cy) == (160.0, 120.0)
    with pytest.raises(ConfigError, match=r"cx = 400 must lie within the image, 0 to width = 320"):
        load_settings(env={}, flags={"camera.width": "320", "camera.cx": "400"})
