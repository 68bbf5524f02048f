"""Random scenes stay inside their config's ranges and are reproducible from their seed."""

import colorsys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.scene import Block, SceneConfig, random_scene
from ravencam.scene.randomise import BLOCK_HUES_DEG


@settings(max_examples=30, derandomize=True, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_scenes_respect_the_config(seed):
    cfg = SceneConfig()
    scene, pose = random_scene(cfg, seed)
    assert [g.label for g in scene.graspers] == ["left_grasper", "right_grasper"]
    assert cfg.blocks[0] <= len(scene.blocks) <= cfg.blocks[1]
    board_y = scene.board.height_mm
    for blk in scene.blocks:
        assert blk.label in ("red_block", "green_block")
        lowest = blk.parts()[0].vertices_mm[:, 1].min()
        assert lowest >= board_y - 1e-6, "no block sinks into the board"
        hue = colorsys.rgb_to_hsv(*blk.material.albedo)[0]
        lo, hi = BLOCK_HUES_DEG[blk.label]
        hue_deg = hue * 360.0
        assert lo <= hue_deg <= hi or lo <= hue_deg - 360.0 <= hi
    # The camera views the board from the configured distance and elevation.
    target_depth = (scene.board.height_mm - pose.position_mm[1]) / pose.optical_axis[1]
    assert cfg.distance_mm[0] - 1e-6 <= target_depth <= cfg.distance_mm[1] + 1e-6
    elevation = np.degrees(np.arcsin(-pose.optical_axis[1]))
    assert cfg.elevation_deg[0] - 1e-6 <= elevation <= cfg.elevation_deg[1] + 1e-6
    im = scene.imaging
    assert cfg.exposure[0] <= im.exposure <= cfg.exposure[1]
    assert cfg.noise_sigma[0] <= im.noise_sigma <= cfg.noise_sigma[1]
    assert cfg.blur_sigma_px[0] <= im.blur_sigma_px <= cfg.blur_sigma_px[1]
    assert cfg.vignetting[0] <= im.vignetting <= cfg.vignetting[1]
    assert all(abs(g - 1.0) <= cfg.white_balance for g in im.white_balance)
    assert cfg.shadow_strength[0] <= scene.lighting.shadow_strength <= cfg.shadow_strength[1]
    assert scene.lighting.direction[1] > 0  # lit from above
    assert cfg.glares[0] <= len(scene.glares) <= cfg.glares[1] and len(scene.bars) <= 1
    for blk in scene.blocks:
        assert cfg.block_side_mm[0] <= blk.side_mm <= cfg.block_side_mm[1]
        assert cfg.block_hole_fraction[0] <= blk.hole_fraction <= cfg.block_hole_fraction[1]
    # The graspers' shafts leave toward their own side of the image and upward.
    h = pose.basis[0]
    left, right = scene.graspers
    assert left.axis @ h > 0 and right.axis @ h < 0
    assert left.axis[1] < 0 and right.axis[1] < 0


def test_the_same_seed_gives_the_same_scene_and_another_seed_another():
    a, pa = random_scene(seed=[3, 7])
    b, pb = random_scene(seed=[3, 7])
    c, _ = random_scene(seed=[3, 8])
    assert np.array_equal(pa.position_mm, pb.position_mm)
    assert np.array_equal(a.board.texture, b.board.texture)
    assert [blk.centre_mm.tolist() for blk in a.blocks] == [blk.centre_mm.tolist() for blk in b.blocks]
    assert not np.array_equal(a.board.texture, c.board.texture)


def test_held_blocks_sit_between_the_jaws():
    cfg = SceneConfig(p_block_held=1.0, blocks=(2, 2))
    scene, _ = random_scene(cfg, 1)
    assert len(scene.blocks) == 2
    for g, blk in zip(scene.graspers, scene.blocks):
        assert isinstance(blk, Block)
        assert g.opening_rad > 0
        assert np.linalg.norm(blk.centre_mm - g.tip_mm) < blk.side_mm


@pytest.mark.parametrize("blocks", [(1, 1), (6, 6)])
def test_block_counts_at_the_range_ends(blocks):
    for seed in range(5):
        scene, _ = random_scene(SceneConfig(blocks=blocks), seed)
        assert len(scene.blocks) == blocks[0]


def test_a_negative_seed_is_refused():
    from ravencam.errors import SceneError

    with pytest.raises(SceneError, match=r"seed -1 is not usable: seeds are integers ≥ 0"):
        random_scene(seed=-1)
