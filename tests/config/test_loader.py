"""Settings layers (defaults < preset < file < env < flags), their sources, saving, and every error."""

from __future__ import annotations

import math
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel, ConfigDict, Field

from ravencam.config import PRESETS, Settings, load_settings, save_settings, settings_from_options
from ravencam.config.loader import (
    describe_keys,
    env_name,
    format_inline,
    parse_assignment,
    parse_value,
    settings_to_toml,
)
from ravencam.errors import ConfigError, ConfigWarning, OutputError


def write(tmp_path, text, name="ravencam.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- layers and sources -------------------------------------------------------------------------------


def test_no_layers_give_the_defaults_all_from_default():
    loaded = load_settings(env={})
    assert loaded.settings == Settings()
    assert set(loaded.sources.values()) == {"default"}
    assert list(loaded.sources) == [info.key for info in describe_keys()]
    settings_, sources = loaded  # also a plain pair
    assert settings_ is loaded.settings and sources is loaded.sources


def test_flags_beat_env_beat_file_beat_defaults(tmp_path):
    path = write(tmp_path, "[control]\nring = 0.6\nband = 0.2\ntolerance = 0.25\n", "my.toml")
    env = {"RAVENCAM_CONTROL__RING": "0.5", "RAVENCAM_CONTROL__BAND": "0.15"}
    settings_, sources = load_settings(path, env=env, flags={"control.ring": 0.4})
    assert (settings_.control.ring, settings_.control.band, settings_.control.tolerance) == (0.4, 0.15, 0.25)
    assert settings_.control.tolerance_shape == "axes"
    assert sources["control.ring"] == "flag"
    assert sources["control.band"] == "env:RAVENCAM_CONTROL__BAND"
    assert sources["control.tolerance"] == f"file:{path}"
    assert sources["control.tolerance_shape"] == "default"


def test_paper_preset_fills_the_defaults_layer_and_everything_overrides_it(tmp_path):
    path = write(tmp_path, 'preset = "paper"\n[control]\nprojection = "central"\n')
    settings_, sources = load_settings(path, env={"RAVENCAM_PAIRING__STRATEGY": "optimal"})
    assert settings_.preset == "paper" and sources["preset"] == f"file:{path}"
    assert (
        settings_.control.tolerance_shape == "disk" and sources["control.tolerance_shape"] == "preset:paper"
    )
    assert settings_.control.projection == "central" and sources["control.projection"] == f"file:{path}"
    assert settings_.pairing.strategy == "optimal" and sources["pairing.strategy"].startswith("env:")
    for key in PRESETS["paper"]:
        assert sources[key] in ("preset:paper", f"file:{path}", "env:RAVENCAM_PAIRING__STRATEGY")


def test_the_preset_is_chosen_by_the_highest_layer(tmp_path):
    path = write(tmp_path, 'preset = "paper"\n')
    settings_, sources = load_settings(path, env={}, flags={"preset": "default"})
    assert settings_ == Settings() and sources["preset"] == "flag"
    settings_, sources = load_settings(env={"RAVENCAM_PRESET": "paper"})
    assert settings_.triangulation.row == "right" and sources["triangulation.row"] == "preset:paper"


def test_file_discovery_explicit_then_env_then_working_directory(tmp_path):
    local = write(tmp_path, "[control]\nring = 0.41\n")
    named = write(tmp_path, "[control]\nring = 0.42\n", "named.toml")
    explicit = write(tmp_path, "[control]\nring = 0.43\n", "explicit.toml")
    assert load_settings(env={}, cwd=tmp_path).settings.control.ring == 0.41
    assert load_settings(env={"RAVENCAM_CONFIG": str(named)}, cwd=tmp_path).settings.control.ring == 0.42
    loaded = load_settings(explicit, env={"RAVENCAM_CONFIG": str(named)}, cwd=tmp_path)
    assert loaded.settings.control.ring == 0.43 and loaded.sources["control.ring"] == f"file:{explicit}"
    local.unlink()
    assert load_settings(env={}, cwd=tmp_path).settings == Settings()


def test_table_of_free_keys_merges_entry_by_entry(tmp_path):
    path = write(tmp_path, "[class_weights]\nleft_grasper = 0.5\nred_block = 3.0\n")
    env = {"RAVENCAM_CLASS_WEIGHTS__RED_BLOCK": "2"}
    settings_, sources = load_settings(path, env=env, flags={"class_weights": {"green_block": 0.25}})
    assert settings_.class_weights == {"left_grasper": 0.5, "red_block": 2.0, "green_block": 0.25}
    assert sources["class_weights.left_grasper"] == f"file:{path}"
    assert sources["class_weights.red_block"] == "env:RAVENCAM_CLASS_WEIGHTS__RED_BLOCK"
    assert sources["class_weights.green_block"] == "flag"


def test_whole_sections_and_arrays_as_flags_and_env():
    settings_, sources = load_settings(
        env={"RAVENCAM_MOUNT__TRANSLATION_MM": "[1, 2.5, -3]"},
        flags={"control": {"ring": 0.45, "band": 0.05}},
    )
    assert settings_.mount.translation_mm == (1.0, 2.5, -3.0)
    assert (settings_.control.ring, settings_.control.band) == (0.45, 0.05)
    assert sources["control.band"] == "flag"


def test_env_names_are_case_insensitive_and_foreign_variables_are_ignored():
    env = {
        "ravencam_control__ring": "0.35",
        "RAVENCAM_LOG_LEVEL": "debug",
        "RAVENCAM_CONFIG": "",
        "HOME": "/",
    }
    with pytest.warns(ConfigWarning, match=r"RAVENCAM_LOG_LEVEL is not a ravencam setting and is ignored"):
        settings_, sources = load_settings(env=env)
    assert settings_.control.ring == 0.35 and sources["control.ring"] == "env:ravencam_control__ring"


def test_string_fields_take_the_raw_text_and_quoted_toml():
    env = {"RAVENCAM_PAIRING__STRATEGY": "paper", "RAVENCAM_CONTROL__PROJECTION": '"paper"'}
    settings_, _ = load_settings(env=env)
    assert settings_.pairing.strategy == "paper" and settings_.control.projection == "paper"


def test_settings_from_options_parses_set_values_by_type(tmp_path):
    path = write(tmp_path, "[camera]\nwidth = 640\n", "c.toml")
    settings_, sources = settings_from_options(
        path, ["camera.height=480", "pairing.strategy=paper", "control.ring = 0.3"], env={}
    )
    assert (settings_.camera.width, settings_.camera.height) == (640, 480)
    assert settings_.pairing.strategy == "paper" and sources["camera.height"] == "flag"
    assert settings_.control.ring == 0.3


def test_the_loader_walks_whatever_sections_the_model_has(tmp_path):
    class Rig(BaseModel):
        """A section no ravencam model has."""

        model_config = ConfigDict(frozen=True, extra="forbid")
        link_mm: float = Field(120.0, gt=0, description="link length, mm")
        port: str | None = Field(None, description="serial URL")

    class Extended(Settings):
        rig: Rig = Rig()

    path = write(tmp_path, '[rig]\nport = "loop://"\n', "rig.toml")
    loaded = load_settings(path, env={"RAVENCAM_RIG__LINK_MM": "150"}, model=Extended)
    assert loaded.settings.rig == Rig(link_mm=150.0, port="loop://")
    assert loaded.sources["rig.link_mm"] == "env:RAVENCAM_RIG__LINK_MM"
    rows = {info.key: info for info in describe_keys(Extended)}
    assert rows["rig.link_mm"].allowed == "float > 0" and rows["rig.port"].allowed == "str (or unset)"
    with pytest.raises(ConfigError, match=r"\[rig\] has no key 'lnk_mm'; allowed keys there: link_mm, port"):
        load_settings(env={}, flags={"rig.lnk_mm": 1}, model=Extended)
    # an unset optional value is left out of the file and loads back as unset
    out = save_settings(Extended(), tmp_path / "saved.toml")
    assert load_settings(out, env={}, model=Extended).settings == Extended()


# --- errors -------------------------------------------------------------------------------------------


def test_missing_files(tmp_path):
    with pytest.raises(ConfigError, match=r"config file not found: .*nope.toml$"):
        load_settings(tmp_path / "nope.toml", env={})
    with pytest.raises(ConfigError, match=r"config file not found: .*gone.toml \(named by RAVENCAM_CONFIG\)"):
        load_settings(env={"RAVENCAM_CONFIG": str(tmp_path / "gone.toml")})


def test_a_directory_is_not_a_config_file(tmp_path):
    with pytest.raises(
        ConfigError, match=r"config file .* \(named by RAVENCAM_CONFIG\) is a directory; expected"
    ):
        load_settings(env={"RAVENCAM_CONFIG": str(tmp_path)})


def test_bad_toml_names_file_line_and_column(tmp_path):
    path = write(tmp_path, "[control]\nring = 0.4\nband = = 1\n")
    with pytest.raises(ConfigError, match=r"ravencam.toml: invalid TOML: .*line 3, column 8") as info:
        load_settings(path, env={})
    assert str(path) in str(info.value)


def test_not_utf8(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"ring = \xff\xfe\n")
    with pytest.raises(ConfigError, match=r"bin.toml: not a UTF-8 text file"):
        load_settings(path, env={})


def test_unknown_section_names_the_file_key_and_allowed_keys(tmp_path):
    path = write(tmp_path, "[contrl]\nring = 0.4\n")
    with pytest.raises(ConfigError) as info:
        load_settings(path, env={})
    message = str(info.value)
    assert f"unknown section [contrl] in {path}" in message
    assert "the top level has no key 'contrl'" in message
    assert "allowed keys there: preset, camera, mount, classes, class_weights" in message


def test_unknown_key_in_a_section(tmp_path):
    path = write(tmp_path, "[control]\nrign = 0.4\n")
    with pytest.raises(
        ConfigError,
        match=rf"unknown setting 'control.rign' in {path}: \[control\] has no key "
        r"'rign'; allowed keys there: ring, band, tolerance",
    ):
        load_settings(path, env={})


def test_unknown_env_and_flag_keys_name_their_source():
    with pytest.raises(ConfigError, match=r"'control.rign' from env:RAVENCAM_CONTROL__RIGN: \[control\]"):
        load_settings(env={"RAVENCAM_CONTROL__RIGN": "1"})
    with pytest.raises(ConfigError, match=r"'camera.fx.x' from flag: 'camera.fx' is a value, not a section"):
        load_settings(env={}, flags={"camera.fx.x": 1})


def test_scalar_where_a_section_belongs(tmp_path):
    path = write(tmp_path, "control = 3\n")
    with pytest.raises(
        ConfigError,
        match=rf"control in {path} is a section and takes a table of keys "
        r"\(ring, band, .*\), got 3",
    ):
        load_settings(path, env={})


def test_wrong_type_names_key_value_source_and_allowed(tmp_path):
    path = write(tmp_path, '[control]\nring = "wide"\n')
    with pytest.raises(ConfigError) as info:
        load_settings(path, env={})
    assert str(info.value) == (
        f"invalid settings: control.ring = 'wide' in {path}: input should be a valid number, "
        "unable to parse string as a number; allowed: float > 0 and ≤ 2"
    )


def test_out_of_range_from_env():
    with pytest.raises(ConfigError) as info:
        load_settings(env={"RAVENCAM_CONTROL__HALF_FOV_DEG": "95"})
    assert str(info.value) == (
        "invalid settings: control.half_fov_deg = 95 from env:RAVENCAM_CONTROL__HALF_FOV_DEG: "
        "input should be less than 90; allowed: float > 0 and < 90"
    )


def test_choice_not_allowed_from_flag():
    with pytest.raises(
        ConfigError,
        match=r"control.tolerance_shape = 'square' from flag: input should be "
        r"'axes' or 'disk'; allowed: one of 'axes', 'disk'",
    ):
        load_settings(env={}, flags={"control.tolerance_shape": "square"})


def test_unknown_preset_is_a_choice_error(tmp_path):
    path = write(tmp_path, 'preset = "fast"\n')
    with pytest.raises(
        ConfigError, match=rf"preset = 'fast' in {path}: .*allowed: one of 'default', 'paper'"
    ):
        load_settings(path, env={})


def test_several_problems_in_one_message():
    with pytest.raises(ConfigError, match=r"camera.width = 0 from flag: .*; control.ring = -1 from flag: "):
        load_settings(env={}, flags={"control.ring": -1, "camera.width": 0})


def test_cross_field_rule_names_the_keys_that_were_set(tmp_path):
    path = write(tmp_path, "[pairing]\nmin_depth_mm = 800\n")
    with pytest.raises(ConfigError) as info:
        load_settings(path, env={"RAVENCAM_PAIRING__MAX_DEPTH_MM": "500"})
    assert str(info.value) == (
        "invalid settings: pairing: min_depth_mm = 800.0 must be below max_depth_mm = 500.0; "
        f"set: pairing.min_depth_mm in {path}, pairing.max_depth_mm from env:RAVENCAM_PAIRING__MAX_DEPTH_MM"
    )


def test_unknown_class_weight(tmp_path):
    with pytest.raises(
        ConfigError,
        match=r"class_weights names unknown classes \['blue_block'\].*"
        r"set: class_weights.blue_block from env:RAVENCAM_CLASS_WEIGHTS__BLUE_BLOCK",
    ):
        load_settings(env={"RAVENCAM_CLASS_WEIGHTS__BLUE_BLOCK": "2"})


def test_error_inside_an_array_of_tables_names_the_position(tmp_path):
    path = write(tmp_path, '[[classes.classes]]\nid = "Bad Id"\nname = "x"\ngroup = "block"\n')
    with pytest.raises(
        ConfigError,
        match=rf"classes.classes = .* \(at classes.classes.0.id\) in {path}: "
        r"string should match pattern",
    ):
        load_settings(path, env={})


def test_bad_assignment():
    with pytest.raises(ConfigError, match=r"--set 'control.ring': expected KEY=VALUE, e.g. control.ring=0.4"):
        settings_from_options(None, ["control.ring"], env={})
    assert parse_assignment("a.b=x=y") == ("a.b", "x=y")


def test_config_error_is_a_value_error():
    with pytest.raises(ValueError):
        load_settings(env={}, flags={"control.ring": 0})


# --- saving -------------------------------------------------------------------------------------------


def test_saved_effective_settings_load_back_equal(tmp_path):
    loaded = load_settings(
        env={"RAVENCAM_PRESET": "paper", "RAVENCAM_CLASS_WEIGHTS__RED_BLOCK": "2.5"},
        flags={"control.ring": 0.42, "mount.rotation_rad": [0.01, 0.0, -0.02]},
    )
    path = save_settings(loaded.settings, tmp_path / "out.toml")
    again = load_settings(path, env={})
    assert again.settings == loaded.settings
    unset = {key for key, value in flat_dump(again.settings).items() if value is None}
    assert {again.sources[key] for key in unset} <= {"default"}  # TOML has no null: unset stays unset
    assert {s for key, s in again.sources.items() if key not in unset} <= {f"file:{path}", "preset:paper"}


def flat_dump(settings_: BaseModel, prefix: str = "") -> dict:
    out = {}
    for name in type(settings_).model_fields:
        value = getattr(settings_, name)
        if isinstance(value, BaseModel):
            out.update(flat_dump(value, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = value
    return out


def test_save_to_a_directory_that_does_not_exist(tmp_path):
    with pytest.raises(
        OutputError, match=r"cannot write the config file '.*missing/out.toml': its folder .* not exist"
    ):
        save_settings(Settings(), tmp_path / "missing" / "out.toml")


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(
    ring=st.floats(0.01, 2.0),
    band=st.floats(0.0, 1.0),
    fov=st.floats(1.0, 89.0),
    shape=st.sampled_from(["axes", "disk"]),
    preset=st.sampled_from(list(PRESETS)),
    mount=st.tuples(finite, finite, finite),
    weights=st.dictionaries(
        st.sampled_from(["left_grasper", "red_block", "green_block"]), st.floats(0.0, 1e6)
    ),
)
def test_toml_round_trip(tmp_path_factory, ring, band, fov, shape, preset, mount, weights):
    original = Settings(
        preset=preset,
        control={"ring": ring, "band": band, "half_fov_deg": fov, "tolerance_shape": shape},
        mount={"translation_mm": mount},
        class_weights=weights,
    )
    path = tmp_path_factory.mktemp("rt") / "s.toml"
    save_settings(original, path)
    assert load_settings(path, env={}).settings == original
    assert Settings.model_validate(tomllib.loads(settings_to_toml(original))) == original


# --- values from text ---------------------------------------------------------------------------------

toml_values = st.recursive(
    st.one_of(st.booleans(), st.integers(-(2**63), 2**63 - 1), finite, st.text(max_size=20)),
    lambda inner: st.lists(inner, max_size=4),
    max_leaves=8,
)


@settings(max_examples=200, derandomize=True)
@given(value=toml_values)
def test_parse_value_reads_back_what_toml_writes(value):
    assert parse_value(format_inline(value)) == value


@settings(max_examples=200, derandomize=True)
@given(text=st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=30))
def test_parse_value_never_fails_and_keeps_unparsable_text(text):
    value = parse_value(text)
    try:
        tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        assert value == text


@settings(max_examples=60, derandomize=True, deadline=None)
@given(ring=st.floats(0.001, 2.0), width=st.integers(1280, 10_000))  # cx = 640 lies within
def test_env_values_parse_to_numbers(ring, width):
    env = {env_name("control.ring"): repr(ring), env_name("camera.width"): str(width)}
    settings_ = load_settings(env=env).settings
    assert settings_.control.ring == ring and settings_.camera.width == width


def test_parse_value_examples():
    assert parse_value("0.4") == 0.4 and parse_value("true") is True and parse_value("[1, 2]") == [1, 2]
    assert parse_value("paper") == "paper" and parse_value('"x y"') == "x y"
    assert parse_value("1979-05-27") == "1979-05-27"  # a TOML date stays text
    assert math.isinf(parse_value("inf"))


def test_env_name():
    assert env_name("control.ring") == "RAVENCAM_CONTROL__RING"
    assert env_name("class_weights.red_block") == "RAVENCAM_CLASS_WEIGHTS__RED_BLOCK"


def test_missing_field_inside_an_array_of_tables(tmp_path):
    path = write(tmp_path, '[[classes.classes]]\nid = "needle"\ngroup = "tool"\n')
    with pytest.raises(
        ConfigError,
        match=rf"classes.classes = .* \(at classes.classes.0.name\) in {path}: "
        r"field required; allowed: array of tables \(id, name, group\) at least 1 long",
    ):
        load_settings(path, env={})
