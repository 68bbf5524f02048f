"""The synthetic dataset writer: ``left/``, ``right/``, ``coco.json``, ``via.json``, ``truth.jsonl``.

Pair ``i`` is drawn from the seed ``[seed, i]``, so a dataset is the same bit for bit whatever the
order or the interruptions. ``truth.jsonl`` gets one line per finished pair (written after its two
images), which makes writing resumable: a second run with the same seed and config continues after
the last complete line. ``coco.json`` and ``via.json`` are rebuilt from ``truth.jsonl`` at the end.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ravencam.config import DEFAULT_CLASSES, ClassList
from ravencam.errors import SceneError
from ravencam.geometry.pose import CameraPose
from ravencam.scene.config import SceneConfig
from ravencam.scene.model import Scene
from ravencam.scene.randomise import random_scene
from ravencam.scene.render import Renderer, StereoRender
from ravencam.scene.rle import decode_rle, mask_polygons
from ravencam.scene.truth import pair_truth

__all__ = [
    "write_dataset",
    "render_pair",
    "read_truth",
    "coco_from_truth",
    "via_from_truth",
    "MANIFEST",
    "FORMAT_VERSION",
]

MANIFEST = "synth.json"
FORMAT_VERSION = 1
EYES = ("left", "right")


def _check_writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        for eye in EYES:
            (out / eye).mkdir(exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise SceneError(f"output folder {out} is not writable: {err.strerror or err}") from err


def _manifest(seed: int, config: SceneConfig, poses: Sequence[Any] | None = None) -> dict[str, Any]:
    out = {
        "format": "ravencam-synth",
        "version": FORMAT_VERSION,
        "seed": seed,
        "config": json.loads(config.model_dump_json()),
    }
    if poses:
        out["poses"] = {"count": len(poses), "sources": sorted({p.source for p in poses})}
    return out


def _pose_order(seed: int, n: int) -> np.ndarray:
    # recorded poses in a fixed shuffled order: consecutive frames of a run are nearly the same view
    return np.random.default_rng([seed, 14]).permutation(n)


def read_truth(path: str | Path) -> list[dict[str, Any]]:
    """The complete lines of a ``truth.jsonl`` (a torn last line, from an interrupted run, is dropped).

    Raises:
        SceneError: a line other than the last is not JSON, or pair ids are not 0, 1, 2, … in order.
    """
    path = Path(path)
    if not path.exists():
        return []
    lines = path.read_text(encoding="utf-8").split("\n")
    out = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as err:
            if number == len(lines) or (number == len(lines) - 1 and not lines[-1]):
                break  # the torn tail of an interrupted write
            raise SceneError(f"{path}:{number} is not valid JSON: {err.msg}") from err
        if entry.get("pair_id") != len(out):
            raise SceneError(f"{path}:{number} has pair_id {entry.get('pair_id')!r}, expected {len(out)}")
        out.append(entry)
    return out


def write_dataset(
    out: str | Path,
    pairs: int,
    seed: int = 0,
    config: SceneConfig | None = None,
    *,
    classes: ClassList = DEFAULT_CLASSES,
    progress: Callable[[int, int], None] | None = None,
    poses: Sequence[Any] | None = None,
) -> Path:
    """Write (or finish writing) a dataset of ``pairs`` stereo pairs into ``out``; returns ``out``.

    ``progress(done, total)`` is called after each pair (and once at the start with what was done).
    ``poses``: :class:`~ravencam.scene.onpolicy.RecordedPose` s (camera poses of closed-loop runs); pair
    ``i`` is a fresh scene composed for one of them (in a shuffled order fixed by ``seed``, cycling when
    there are fewer poses than pairs), and its truth line names the pose (``recorded_pose``).

    Raises:
        SceneError: ``pairs`` ≤ 0 or ``seed`` < 0; ``out`` not writable, not a synth dataset, made
            with another seed or config, or already holding more pairs.
    """
    if pairs <= 0:
        raise SceneError(f"pairs must be ≥ 1, got {pairs}")
    if seed < 0:
        raise SceneError(f"seed must be ≥ 0, got {seed}")
    cfg = config if config is not None else SceneConfig()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SceneError(f"output {out} exists and is not a folder")
    manifest = _manifest(seed, cfg, poses)
    manifest_path = out / MANIFEST
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise SceneError(f"cannot read {manifest_path}: {err}") from err
        if old.get("seed") != seed:
            raise SceneError(
                f"{out} was written with seed {old.get('seed')}, this run has seed {seed}; "
                "resume with the same seed or pick an empty folder"
            )
        if old.get("config") != manifest["config"]:
            differ = sorted(
                k for k in manifest["config"] if manifest["config"][k] != (old.get("config") or {}).get(k)
            )
            raise SceneError(
                f"{out} was written with another scene config (differing keys: {', '.join(differ)}); "
                "resume with the same config or pick an empty folder"
            )
        if old.get("poses") != manifest.get("poses"):
            raise SceneError(
                f"{out} was written with other recorded poses ({old.get('poses')}); resume with the same "
                "--poses or pick an empty folder"
            )
    elif out.exists() and any(out.iterdir()):
        raise SceneError(f"output folder {out} is not empty and holds no {MANIFEST}; pick an empty folder")
    _check_writable(out)
    if not manifest_path.exists():
        _atomic_write(manifest_path, json.dumps(manifest, indent=1))

    truth_path = out / "truth.jsonl"
    done = read_truth(truth_path)
    if len(done) > pairs:
        raise SceneError(f"{out} already holds {len(done)} pairs, more than the {pairs} asked for")
    # Rewrite without a torn tail so appends start on a fresh line.
    _atomic_write(truth_path, "".join(json.dumps(e, separators=(",", ":")) + "\n" for e in done))
    if progress:
        progress(len(done), pairs)

    renderer = Renderer(cfg.camera)
    order = _pose_order(seed, len(poses)) if poses else None
    ext = cfg.image_format
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if ext == "jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    try:
        with truth_path.open("a", encoding="utf-8") as log:
            for i in range(len(done), pairs):
                recorded = poses[order[i % len(poses)]] if poses else None
                entry = _make_pair(renderer, cfg, seed, i, ext, params, out, recorded)
                log.write(json.dumps(entry, separators=(",", ":")) + "\n")
                log.flush()
                done.append(entry)
                if progress:
                    progress(i + 1, pairs)
        _atomic_write(out / "coco.json", json.dumps(coco_from_truth(done, classes)))
        _atomic_write(out / "via.json", json.dumps(via_from_truth(done, out)))
    except OSError as err:
        raise SceneError(f"cannot write into {out}: {err.strerror or err}") from err
    return out


def render_pair(
    renderer: Renderer, config: SceneConfig, seed: int, pair_id: int, pose: CameraPose | None = None
) -> tuple[Scene, StereoRender]:
    """Pair ``pair_id`` of the dataset of ``seed``: its scene (seed ``[seed, pair_id]``, composed for
    ``pose`` when given) and rendering."""
    scene, pose = random_scene(config, [seed, pair_id], pose=pose)
    noise_seed = int(np.random.SeedSequence([seed, pair_id, 1]).generate_state(1)[0])
    return scene, renderer.render(scene, pose, noise_seed=noise_seed)


def _make_pair(
    renderer: Renderer,
    cfg: SceneConfig,
    seed: int,
    i: int,
    ext: str,
    params: list[int],
    out: Path,
    recorded: Any = None,
) -> dict[str, Any]:
    scene, render = render_pair(renderer, cfg, seed, i, None if recorded is None else recorded.scene_pose)
    truth = pair_truth(scene, render)
    names = {}
    for eye_name, eye in (("left", render.left), ("right", render.right)):
        rel = f"{eye_name}/{i:06d}.{ext}"
        ok, buf = cv2.imencode(f".{ext}", cv2.cvtColor(eye.image, cv2.COLOR_RGB2BGR), params)
        if not ok:
            raise SceneError(f"OpenCV could not encode {rel} as {ext}")
        tmp = out / f"{rel}.part"
        tmp.write_bytes(buf.tobytes())
        os.replace(tmp, out / rel)
        names[eye_name] = rel
    entry = {"pair_id": i, "seed": [seed, i], **{f"{k}_image": v for k, v in names.items()}}
    entry.update(truth.to_json(render))
    if recorded is not None:
        entry["recorded_pose"] = recorded.to_json()
    return entry


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _eye_objects(entry: dict[str, Any], eye: str) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    for obj in entry["objects"]:
        if obj[eye]["visible_px"] > 0:
            yield obj, obj[eye]


def coco_from_truth(entries: list[dict[str, Any]], classes: ClassList = DEFAULT_CLASSES) -> dict[str, Any]:
    """One COCO file for both eyes: image id ``2·pair + eye + 1`` (left 0, right 1), with ``eye``
    and ``pair_id``.

    Each annotation's ``segmentation`` is the visible mask as compressed RLE; ``bbox`` and ``area`` come
    from it; ``instance_id`` pairs an object across the eyes; graspers carry their jaw tip ``point``.
    """
    images, annotations = [], []
    for entry in entries:
        cam = entry["camera"]
        for k, eye in enumerate(EYES):
            image_id = 2 * entry["pair_id"] + k + 1
            images.append(
                {
                    "id": image_id,
                    "file_name": entry[f"{eye}_image"],
                    "width": cam["width"],
                    "height": cam["height"],
                    "eye": eye,
                    "pair_id": entry["pair_id"],
                }
            )
            for obj, seen in _eye_objects(entry, eye):
                x1, y1, x2, y2 = seen["box"]
                ann = {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": classes.index_of(obj["label"]),
                    "bbox": [x1, y1, x2 - x1, y2 - y1],
                    "area": seen["visible_px"],
                    "segmentation": seen["mask"],
                    "iscrowd": 0,
                    "instance_id": obj["instance_id"],
                    "truncated": seen["truncated"],
                    "visible_fraction": seen["visible_fraction"],
                }
                if "tip_px" in seen:
                    ann["point"] = seen["tip_px"]
                annotations.append(ann)
    categories = [
        {"id": classes.index_of(c.id), "name": c.id, "display_name": c.name, "supercategory": c.group}
        for c in classes.classes
    ]
    return {
        "info": {"description": "ravencam synthetic dry-lab stereo pairs", "version": str(FORMAT_VERSION)},
        "images": images,
        "annotations": annotations,
        "categories": categories,
    }


def via_from_truth(entries: list[dict[str, Any]], root: Path) -> dict[str, Any]:
    """VIA 2.x annotations (the ``Export Annotations (as json)`` form): one entry per image keyed
    ``filename + size``; one polygon region per connected visible part, attributes ``class``
    (the class id) and ``instance`` (the instance id, shared by a split object's parts and both eyes).
    """
    out: dict[str, Any] = {}
    for entry in entries:
        for eye in EYES:
            name = entry[f"{eye}_image"]
            size = (root / name).stat().st_size
            regions = []
            for obj, seen in _eye_objects(entry, eye):
                for poly in mask_polygons(decode_rle(seen["mask"])):
                    regions.append(
                        {
                            "shape_attributes": {
                                "name": "polygon",
                                "all_points_x": poly[:, 0].tolist(),
                                "all_points_y": poly[:, 1].tolist(),
                            },
                            "region_attributes": {"class": obj["label"], "instance": str(obj["instance_id"])},
                        }
                    )
            out[f"{name}{size}"] = {"filename": name, "size": size, "regions": regions, "file_attributes": {}}
    return out
