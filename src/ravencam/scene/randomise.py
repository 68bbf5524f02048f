"""Random dry-lab scenes from a seed: everything a :class:`Scene` holds, drawn from a :class:`SceneConfig`.

One seed gives one scene and one camera pose, bit for bit: all draws come from one
``numpy.random.Generator`` in a fixed order. A dataset seeds pair ``i`` with ``[seed, i]``.
"""

from __future__ import annotations

import colorsys

import cv2
import numpy as np

from ravencam.config import DEFAULT_CLASSES
from ravencam.errors import SceneError
from ravencam.geometry.pose import CameraPose
from ravencam.scene.config import SceneConfig
from ravencam.scene.mesh import rotation_about
from ravencam.scene.model import (
    UP,
    Bar,
    Block,
    Board,
    Glare,
    Grasper,
    Imaging,
    Lighting,
    Material,
    Peg,
    Scene,
)

__all__ = ["random_scene", "grasp", "block_material", "board_point_at_pixel", "BLOCK_HUES_DEG"]

BLOCK_HUES_DEG = {"red_block": (-8.0, 8.0), "green_block": (105.0, 140.0)}
"""Hue range of each block class, degrees (the class's colour range)."""

_TEXTURE_PX_PER_MM = 2.0
_DRAPE_MARGIN_MM = 60.0  # drape in the texture around the board: shadows fall on it too


def block_material(label: str, rng: np.random.Generator) -> Material:
    """A block colour drawn within its class's hue range, saturation 0.6–0.95, value 0.55–0.95."""
    lo, hi = BLOCK_HUES_DEG[label]
    hue = (rng.uniform(lo, hi) % 360.0) / 360.0
    rgb = colorsys.hsv_to_rgb(hue, rng.uniform(0.6, 0.95), rng.uniform(0.55, 0.95))
    return Material(tuple(float(c) for c in rgb), float(rng.uniform(0.05, 0.3)), float(rng.uniform(8, 40)))


def board_point_at_pixel(
    pose: CameraPose, fx: float, fy: float, cx: float, cy: float, u_px: float, v_px: float, plane_y_mm: float
) -> np.ndarray | None:
    """Arm-frame point where the midpoint camera's ray through ``(u, v)`` px meets ``y = plane_y``."""
    ray_cam = np.array([(u_px - cx) / fx, (v_px - cy) / fy, 1.0])
    ray = pose.cam_from_arm.T @ ray_cam
    if ray[1] >= -1e-6 or pose.position_mm[1] <= plane_y_mm:
        return None
    t = (plane_y_mm - pose.position_mm[1]) / ray[1]
    return pose.position_mm + t * ray


def random_scene(
    config: SceneConfig | None = None, seed: int | list[int] = 0, pose: CameraPose | None = None
) -> tuple[Scene, CameraPose]:
    """A random scene and the camera pose it is meant to be seen from.

    ``seed`` is anything ``numpy.random.default_rng`` takes (an int ≥ 0, or ``[seed, pair]``). ``pose``:
    compose the scene for this camera pose (in the scene's frame, e.g. one recorded in a closed-loop
    run) instead of drawing one; the objects are placed in its view as in a drawn one's.

    Raises:
        SceneError: the seed is negative or not an integer.
    """
    cfg = config if config is not None else SceneConfig()
    for label in ("left_grasper", "right_grasper", "red_block", "green_block"):
        DEFAULT_CLASSES.lookup(label)  # the scene draws exactly these classes
    try:
        rng = np.random.default_rng(seed)
    except (TypeError, ValueError) as err:
        raise SceneError(f"seed {seed!r} is not usable: seeds are integers ≥ 0 (or lists of them)") from err
    cam = cfg.camera
    board_c = np.asarray(cfg.board_centre_mm, float)
    board_yaw = float(np.deg2rad(rng.uniform(-10, 10)))

    # Camera: look at a point near the board centre from the drawn elevation, azimuth and distance.
    el = np.deg2rad(rng.uniform(*cfg.elevation_deg))
    az = np.deg2rad(rng.uniform(*cfg.azimuth_deg))
    n = np.array([np.cos(el) * np.cos(az), -np.sin(el), np.cos(el) * np.sin(az)])
    spread = cfg.target_spread_mm
    target = board_c + np.array([rng.uniform(-spread, spread), 0.0, rng.uniform(-spread, spread)])
    distance = rng.uniform(*cfg.distance_mm)
    if pose is None:
        pose = CameraPose(target - distance * n, n)
        if cfg.roll_deg != (0.0, 0.0):  # drawn only when asked: default scenes keep their seeds' draws
            h0, v0, _ = pose.basis
            roll = np.deg2rad(rng.uniform(*cfg.roll_deg))
            pose = CameraPose(pose.position_mm, n, np.cos(roll) * h0 + np.sin(roll) * v0)
    h = pose.basis[0]
    n = pose.basis[2]

    def pixel_to_board(u_frac: float, v_frac: float, height_mm: float) -> np.ndarray | None:
        return board_point_at_pixel(
            pose,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            u_frac * cam.width,
            v_frac * cam.height,
            board_c[1] + height_mm,
        )

    margin = cfg.view_margin

    # Pegs: a grid centred near the board centre.
    rows = int(rng.integers(cfg.peg_rows[0], cfg.peg_rows[1] + 1))
    cols = int(rng.integers(cfg.peg_cols[0], cfg.peg_cols[1] + 1))
    spacing = rng.uniform(*cfg.peg_spacing_mm)
    peg_radius = rng.uniform(1.6, 2.6)
    peg_height = rng.uniform(14.0, 26.0)
    peg_rgb = colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.0, 0.35), rng.uniform(0.6, 0.95))
    peg_mat = Material(tuple(float(c) for c in peg_rgb), 0.25, 30.0)
    c_yaw, s_yaw = np.cos(board_yaw), np.sin(board_yaw)
    axis_u, axis_w = np.array([c_yaw, 0.0, -s_yaw]), np.array([s_yaw, 0.0, c_yaw])
    grid_offset = rng.uniform(-10, 10, size=2)
    pegs = []
    for r in range(rows):
        for c in range(cols):
            du = (c - 0.5 * (cols - 1)) * spacing + grid_offset[0]
            dw = (r - 0.5 * (rows - 1)) * spacing + grid_offset[1]
            pegs.append(Peg(board_c + du * axis_u + dw * axis_w, peg_radius, peg_height, peg_mat))

    # Graspers: tips in the image's left and right parts; shafts leave toward their own side and up.
    n_blocks = int(rng.integers(cfg.blocks[0], cfg.blocks[1] + 1))
    blocks: list[Block] = []
    graspers = []
    horiz_n = np.array([n[0], 0.0, n[2]]) / np.linalg.norm([n[0], n[2]])
    for label, side, u_range in (("left_grasper", -1.0, (0.1, 0.55)), ("right_grasper", 1.0, (0.45, 0.9))):
        holds = len(blocks) < n_blocks and rng.uniform() < cfg.p_block_held
        height = rng.uniform(18.0, 50.0) if holds else rng.uniform(3.0, 45.0)
        tip = None
        for _ in range(20):
            tip = pixel_to_board(rng.uniform(*u_range), rng.uniform(0.15 - margin, 0.9 + margin), height)
            if tip is not None:
                break
        if tip is None:
            tip = board_c + height * UP
        back = side * h * 1.0 + UP * rng.uniform(0.35, 1.0) - horiz_n * rng.uniform(-0.3, 0.5)
        axis = -back / np.linalg.norm(back)
        roll = rng.uniform(-np.pi, np.pi)
        opening = rng.uniform(0.3, 0.9) if rng.uniform() < cfg.p_jaws_open else 0.0
        shaft_grey = rng.uniform(0.15, 0.7)  # black-anodised to bright steel shafts
        jaw_grey = rng.uniform(0.3, 0.65)
        g = Grasper(
            label,
            tip,
            axis,
            roll,
            opening,
            shaft_radius_mm=rng.uniform(3.5, 4.5),
            jaw_length_mm=rng.uniform(10.0, 16.0),
            shaft_material=Material(
                (shaft_grey, shaft_grey * 1.02, shaft_grey * 1.05), rng.uniform(0.3, 0.8), rng.uniform(20, 60)
            ),
            jaw_material=Material((jaw_grey,) * 3, rng.uniform(0.3, 0.7), rng.uniform(20, 50)),
        )
        if holds:
            blk_label = "red_block" if rng.uniform() < 0.5 else "green_block"
            side_mm = rng.uniform(*cfg.block_side_mm)
            height_mm = rng.uniform(*cfg.block_height_mm)
            hole = rng.uniform(*cfg.block_hole_fraction)
            g, blk = grasp(g, blk_label, side_mm, height_mm, block_material(blk_label, rng), hole)
            blocks.append(blk)
        graspers.append(g)

    # Blocks on pegs or on the board, apart from each other and from the pegs.
    free_pegs = list(range(len(pegs)))
    rng.shuffle(free_pegs)
    while len(blocks) < n_blocks:
        label = "red_block" if rng.uniform() < 0.5 else "green_block"
        side_mm = rng.uniform(*cfg.block_side_mm)
        height_mm = rng.uniform(*cfg.block_height_mm)
        mat = block_material(label, rng)
        hole = rng.uniform(*cfg.block_hole_fraction)
        yaw = rng.uniform(-np.pi, np.pi)
        base = None
        if free_pegs and rng.uniform() < cfg.p_block_on_peg:
            base = pegs[free_pegs.pop()].base_mm
            if not _clear(base, blocks, [], side_mm):
                base = None
        if base is None:
            for _ in range(30):
                cand = pixel_to_board(rng.uniform(-margin, 1 + margin), rng.uniform(-margin, 1 + margin), 0.0)
                if cand is not None and _clear(cand, blocks, pegs, side_mm):
                    base = cand
                    break
        if base is None:
            if not free_pegs:
                break
            base = pegs[free_pegs.pop()].base_mm
        blocks.append(Block.resting(label, base, yaw, side_mm, height_mm, mat, hole))

    bars = []
    if rng.uniform() < cfg.p_bar:
        centre = pixel_to_board(rng.uniform(0.2, 0.8), rng.uniform(-0.05, 0.3), rng.uniform(30.0, 90.0))
        if centre is not None:
            direction = rotation_about(UP, rng.uniform(-0.5, 0.5)) @ h
            rot = np.column_stack([direction, UP, np.cross(direction, UP)])
            bars.append(
                Bar(
                    centre,
                    rot,
                    (600.0, rng.uniform(8, 18), rng.uniform(8, 18)),
                    Material((rng.uniform(0.45, 0.7),) * 3, 0.6, 30.0),
                )
            )

    glares = []
    for _ in range(int(rng.integers(cfg.glares[0], cfg.glares[1] + 1))):
        at = pixel_to_board(rng.uniform(0, 1), rng.uniform(0, 1), 0.05)
        if at is not None:
            glares.append(Glare(at, rng.uniform(2.0, 8.0), rng.uniform(0.3, 0.8)))

    light_el = np.deg2rad(rng.uniform(45, 85))
    light_az = rng.uniform(-np.pi, np.pi)
    lighting = Lighting(
        direction=np.array(
            [np.cos(light_el) * np.cos(light_az), np.sin(light_el), np.cos(light_el) * np.sin(light_az)]
        ),
        key=rng.uniform(0.4, 0.65),
        headlight=rng.uniform(0.3, 0.55),
        ambient=rng.uniform(0.1, 0.25),
        shadow_strength=rng.uniform(*cfg.shadow_strength),
        shadow_blur_mm=rng.uniform(0.8, 3.0),
    )
    wb = cfg.white_balance
    imaging = Imaging(
        exposure=rng.uniform(*cfg.exposure),
        white_balance=tuple(float(x) for x in rng.uniform(1 - wb, 1 + wb, size=3)),
        vignetting=rng.uniform(*cfg.vignetting),
        blur_sigma_px=rng.uniform(*cfg.blur_sigma_px),
        noise_sigma=rng.uniform(*cfg.noise_sigma),
    )
    drape = tuple(int(x) for x in rng.integers(20, 70, size=3))
    texture = _board_texture(
        rng,
        cfg.board_size_mm,
        pegs,
        board_c,
        axis_u,
        axis_w,
        int(rng.integers(cfg.stains[0], cfg.stains[1] + 1)),
        drape,
    )
    board = Board(board_c, tuple(cfg.board_size_mm), texture, board_yaw, drape, _DRAPE_MARGIN_MM)
    seed_value = seed if isinstance(seed, int) else None
    scene = Scene(
        board,
        tuple(pegs),
        tuple(blocks),
        tuple(graspers),
        tuple(bars),
        tuple(glares),
        lighting,
        imaging,
        seed_value,
    )
    return scene, pose


def grasp(
    g: Grasper, label: str, side_mm: float, height_mm: float, material: Material, hole_fraction: float = 0.0
) -> tuple[Grasper, Block]:
    """The grasper with its jaws closed on a new block, and that block (held between the jaws)."""
    reach = 0.6 * g.jaw_length_mm
    half = float(np.arcsin(min(0.95, 0.5 * height_mm / reach)))
    held = Grasper(**{**g.__dict__, "opening_rad": 2 * half})
    rot = held.rotation
    centre = held.pivot_mm + rot @ np.array([0.0, 0.0, reach + 0.25 * side_mm])
    # The prism's axis (block z) along the jaws' opening direction (grasper y): jaws clamp its faces.
    block_rot = rot @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]).T
    return held, Block(label, centre, block_rot, side_mm, height_mm, material, hole_fraction)


def _clear(base: np.ndarray, blocks: list[Block], pegs: list[Peg], side_mm: float) -> bool:
    for b in blocks:
        if np.linalg.norm((b.centre_mm - base)[[0, 2]]) < 0.6 * (side_mm + b.side_mm) + 1.0:
            return False
    for p in pegs:
        if np.linalg.norm((p.base_mm - base)[[0, 2]]) < 0.6 * side_mm + p.radius_mm:
            return False
    return True


def _board_texture(rng, size_mm, pegs, centre, axis_u, axis_w, n_stains, drape) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB: the drape's margin around a board of a base colour with low-frequency
    mottling, grain, rings around the pegs and stains."""
    ppm, margin = _TEXTURE_PX_PER_MM, _DRAPE_MARGIN_MM
    w_px = int(round((size_mm[0] + 2 * margin) * ppm))
    h_px = int(round((size_mm[1] + 2 * margin) * ppm))
    base = np.array(colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.02, 0.3), rng.uniform(0.55, 0.9)))
    mottle = cv2.resize(
        rng.standard_normal((9, 12)).astype(np.float32), (w_px, h_px), interpolation=cv2.INTER_CUBIC
    )
    grain = rng.standard_normal((h_px // 2, w_px // 2)).astype(np.float32)
    grain = cv2.resize(grain, (w_px, h_px), interpolation=cv2.INTER_LINEAR)
    lum = 1.0 + np.float32(rng.uniform(0.03, 0.08)) * mottle + np.float32(rng.uniform(0.01, 0.04)) * grain
    drape_lum = 1.0 + np.float32(0.05) * grain
    x0, y0 = int(round(margin * ppm)), int(round(margin * ppm))
    x1, y1 = w_px - x0, h_px - y0
    # One grey level times a colour, channel by channel in OpenCV: float64 broadcasts cost ~10× more.
    tex = cv2.merge([cv2.convertScaleAbs(drape_lum, alpha=float(c)) for c in drape])
    board = lum[y0:y1, x0:x1]
    tex[y0:y1, x0:x1] = cv2.merge([cv2.convertScaleAbs(board, alpha=255.0 * float(c)) for c in base])

    def to_px(point_mm):
        d = point_mm - centre
        return (d @ axis_u + 0.5 * size_mm[0] + margin) * ppm, (d @ axis_w + 0.5 * size_mm[1] + margin) * ppm

    ring = tuple(int(c) for c in np.clip(255 * base * rng.uniform(0.5, 0.8), 0, 255))
    for peg in pegs:
        px = to_px(peg.base_mm)
        cv2.circle(
            tex,
            (int(px[0] * 16), int(px[1] * 16)),
            int((peg.radius_mm + 2.5) * ppm * 16),
            ring,
            2,
            cv2.LINE_AA,
            4,
        )
    for _ in range(n_stains):
        cx_px, cy_px = int(rng.uniform(x0, x1)), int(rng.uniform(y0, y1))
        axes = (int(rng.uniform(4, 40)), int(rng.uniform(3, 25)))
        hsv = (rng.uniform(0.95, 1.08) % 1, rng.uniform(0.3, 0.8), rng.uniform(0.2, 0.6))
        colour = tuple(int(c * 255) for c in colorsys.hsv_to_rgb(*hsv))
        angle, alpha = rng.uniform(0, 180), rng.uniform(0.15, 0.5)
        # Blend only around the stain: a whole-texture blend per stain costs ~10× more.
        r = axes[0] + 2
        bx0, by0 = max(0, cx_px - r), max(0, cy_px - r)
        bx1, by1 = min(w_px, cx_px + r + 1), min(h_px, cy_px + r + 1)
        view = tex[by0:by1, bx0:bx1]
        overlay = view.copy()
        cv2.ellipse(overlay, (cx_px - bx0, cy_px - by0), axes, angle, 0, 360, colour, -1, cv2.LINE_AA)
        cv2.addWeighted(overlay, alpha, view, 1 - alpha, 0, dst=view)
    return tex
