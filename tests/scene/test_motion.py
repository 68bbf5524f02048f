"""The scripted block transfer: grasp, lift, carry, place, as a pure function of the frame index."""

import numpy as np
import pytest
from scene_helpers import BOARD_Y, block_at, grasper_at, looking_down, scene_of

from ravencam.errors import SceneError
from ravencam.scene import PHASES, Peg, Renderer, block_transfer, pair_truth


@pytest.fixture
def start():
    pegs = (Peg(np.array([300.0, BOARD_Y, 40.0])), Peg(np.array([300.0, BOARD_Y, -40.0])))
    blk = block_at((320.0, BOARD_Y, -40.0))
    g = grasper_at((290.0, BOARD_Y + 30.0, 20.0), opening=0.2)
    return scene_of([blk], [g], pegs=pegs)


def test_the_block_travels_with_the_tip_and_lands_on_the_target(start):
    target = np.array([300.0, BOARD_Y, 40.0])
    tr = block_transfer(start, frames=60, target_mm=target)
    assert len(tr) == 60
    assert [s.graspers[0].tip_mm.tolist() for s in tr] == [
        tr.scene_at(i).graspers[0].tip_mm.tolist() for i in range(60)
    ]
    phases = [tr.phase_at(i)[0] for i in range(60)]
    assert phases[0] == "approach" and phases[-1] == "retreat"
    assert [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]] == [name for name, _ in PHASES]
    b0 = start.blocks[0]
    offsets = []
    for i in range(60):
        scene = tr.scene_at(i)
        g, b = scene.graspers[0], scene.blocks[0]
        name = phases[i]
        if name in ("approach", "descend", "grasp"):
            assert np.allclose(b.centre_mm, b0.centre_mm)
        if name in ("lift", "carry", "lower"):
            offsets.append(b.centre_mm - g.tip_mm)
            assert g.opening_rad == 0.0
        assert b.parts()[0].vertices_mm[:, 1].min() >= BOARD_Y - 1e-6
    assert np.ptp(np.array(offsets), axis=0).max() < 1e-9, "held rigidly"
    end = tr.scene_at(59).blocks[0]
    assert np.allclose(end.centre_mm, target + [0.0, 0.5 * b0.height_mm, 0.0])
    assert max(tr.scene_at(i).blocks[0].centre_mm[1] for i in range(60)) >= b0.centre_mm[1] + 39.0


def test_default_target_is_the_free_peg_farthest_away(start):
    tr = block_transfer(start, frames=16)
    assert np.allclose(tr.target_mm, [300.0, BOARD_Y, 40.0])


def test_each_frame_renders_with_truth_that_follows_the_block(start):
    tr = block_transfer(start, frames=16)
    pose = looking_down(220.0)
    renderer = Renderer()
    first = pair_truth(tr.scene_at(0), renderer.render(tr.scene_at(0), pose)).objects[1]
    last = pair_truth(tr.scene_at(15), renderer.render(tr.scene_at(15), pose)).objects[1]
    assert first.left.in_view and last.left.in_view
    assert np.linalg.norm(last.reference_mm - first.reference_mm) == pytest.approx(80.0, abs=25.0)
    assert last.left.centre_px[0] > first.left.centre_px[0]  # +z is the image's right here


def test_bad_transfers_are_refused(start):
    with pytest.raises(SceneError, match="no grasper 'left_grasper' in the scene"):
        block_transfer(start, grasper="left_grasper")
    with pytest.raises(SceneError, match="frames ≥ 8"):
        block_transfer(start, frames=3)
    tr = block_transfer(start, frames=10)
    with pytest.raises(SceneError, match="frame 10 out of range 0..9"):
        tr.scene_at(10)
    with pytest.raises(SceneError, match="no block to transfer"):
        block_transfer(scene_of([], start.graspers))
