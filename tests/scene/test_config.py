"""Scene config files: valid keys load, unknown or bad ones fail with the key and the file named."""

import pytest

from ravencam.errors import ConfigError
from ravencam.scene import SceneConfig, load_scene_config


def test_a_config_file_sets_ranges_and_the_camera(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(
        'blocks = [2, 3]\nimage_format = "png"\n[camera]\nwidth = 640\nheight = 360\nfx = 350.0\n'
    )
    cfg = load_scene_config(path)
    assert cfg.blocks == (2, 3) and cfg.image_format == "png" and cfg.camera.width == 640
    assert cfg.distance_mm == SceneConfig().distance_mm


@pytest.mark.parametrize(
    "text, needle",
    [
        ("blockz = [1, 2]\n", "unknown key 'blockz'"),
        ("[camera]\nfocal = 3\n", "unknown key 'camera.focal'"),
        ("blocks = [5, 2]\n", "blocks"),
        ("p_bar = 2.0\n", "p_bar"),
        ('image_format = "gif"\n', "image_format"),
        ("blocks = [1, \n", "not valid TOML"),
    ],
)
def test_bad_config_files_name_the_key_and_the_file(tmp_path, text, needle):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_scene_config(path)
    assert needle in str(err.value) and str(path) in str(err.value)


def test_a_missing_config_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read scene config .*nope.toml"):
        load_scene_config(tmp_path / "nope.toml")
