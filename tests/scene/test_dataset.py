"""Written datasets: load in pycocotools, match the documented schema, resume, stay deterministic."""

import json

import numpy as np
import pytest
from pycocotools.coco import COCO

from ravencam.config import DEFAULT_CLASSES, StereoCamera
from ravencam.errors import SceneError
from ravencam.scene import SceneConfig
from ravencam.scene.dataset import read_truth, write_dataset
from ravencam.scene.rle import decode_rle

SMALL = SceneConfig(camera=StereoCamera().scaled(320, 180), image_format="png")

# The schema of docs/formats.md ("Synthetic dataset"), as required keys and their types.
NUM = (int, float)
PAIR_KEYS = {
    "pair_id": int,
    "seed": list,
    "left_image": str,
    "right_image": str,
    "camera": dict,
    "pose": dict,
    "objects": list,
}
OBJECT_KEYS = {
    "instance_id": int,
    "label": str,
    "centre_mm": list,
    "depth_mm": float,
    "left": dict,
    "right": dict,
}
EYE_KEYS = {
    "centre_px": list,
    "box": (list, type(None)),
    "visible_px": int,
    "unoccluded_px": int,
    "visible_fraction": NUM,
    "truncated": bool,
    "mask": dict,
}
COCO_IMAGE_KEYS = {"id": int, "file_name": str, "width": int, "height": int, "eye": str, "pair_id": int}
COCO_ANN_KEYS = {
    "id": int,
    "image_id": int,
    "category_id": int,
    "bbox": list,
    "area": int,
    "segmentation": dict,
    "iscrowd": int,
    "instance_id": int,
    "truncated": bool,
    "visible_fraction": NUM,
}


def check_keys(entry: dict, schema: dict, where: str) -> None:
    for key, kind in schema.items():
        assert key in entry, f"{where}: missing {key}"
        assert isinstance(entry[key], kind), f"{where}.{key}: {type(entry[key]).__name__}"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds") / "out", 4, seed=11, config=SMALL)


def test_the_dataset_matches_the_documented_schema(dataset):
    assert sorted(p.name for p in dataset.iterdir()) == [
        "coco.json",
        "left",
        "right",
        "synth.json",
        "truth.jsonl",
        "via.json",
    ]
    entries = read_truth(dataset / "truth.jsonl")
    assert [e["pair_id"] for e in entries] == [0, 1, 2, 3]
    for e in entries:
        check_keys(e, PAIR_KEYS, f"pair {e['pair_id']}")
        assert (dataset / e["left_image"]).is_file() and (dataset / e["right_image"]).is_file()
        assert len(e["pose"]["position_mm"]) == 3 and len(e["pose"]["optical_axis"]) == 3
        assert {o["label"] for o in e["objects"]} <= set(DEFAULT_CLASSES.ids)
        for o in e["objects"]:
            check_keys(o, OBJECT_KEYS, "object")
            assert ("tip_mm" in o) == o["label"].endswith("grasper")
            for eye in ("left", "right"):
                check_keys(o[eye], EYE_KEYS, f"object.{eye}")
                assert decode_rle(o[eye]["mask"]).sum() == o[eye]["visible_px"]
    coco = json.loads((dataset / "coco.json").read_text())
    for img in coco["images"]:
        check_keys(img, COCO_IMAGE_KEYS, "coco image")
        assert img["eye"] in ("left", "right")
    for ann in coco["annotations"]:
        check_keys(ann, COCO_ANN_KEYS, "coco annotation")
    via = json.loads((dataset / "via.json").read_text())
    assert len(via) == 8
    for key, entry in via.items():
        assert key == entry["filename"] + str(entry["size"])
        assert entry["size"] == (dataset / entry["filename"]).stat().st_size
        for region in entry["regions"]:
            shape = region["shape_attributes"]
            assert (
                shape["name"] == "polygon" and len(shape["all_points_x"]) == len(shape["all_points_y"]) >= 3
            )
            assert region["region_attributes"]["class"] in DEFAULT_CLASSES.ids


def test_coco_loads_in_pycocotools_with_exact_masks(dataset):
    coco = COCO(str(dataset / "coco.json"))
    entries = read_truth(dataset / "truth.jsonl")
    assert len(coco.getImgIds()) == 8
    assert [c["name"] for c in coco.loadCats(coco.getCatIds())] == list(DEFAULT_CLASSES.ids)
    for img in coco.loadImgs(coco.getImgIds()):
        entry = entries[img["pair_id"]]
        assert img["file_name"] == entry[f"{img['eye']}_image"]
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        assert len(anns) == sum(o[img["eye"]]["visible_px"] > 0 for o in entry["objects"])
        for ann in anns:
            mask = coco.annToMask(ann).astype(bool)
            assert mask.sum() == ann["area"]
            ys, xs = np.nonzero(mask)
            assert ann["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
    # The same instance id names one object in both eyes of a pair (the stereo correspondence).
    images = {img["id"]: img for img in coco.dataset["images"]}
    seen = {}
    for a in coco.dataset["annotations"]:
        img = images[a["image_id"]]
        seen.setdefault((img["pair_id"], a["instance_id"]), {})[img["eye"]] = a["category_id"]
    assert any(len(eyes) == 2 for eyes in seen.values())
    assert all(len(set(eyes.values())) == 1 for eyes in seen.values())


def test_a_dataset_is_deterministic_and_resumes_to_the_same_bytes(tmp_path, dataset):
    out = tmp_path / "again"
    write_dataset(out, 2, seed=11, config=SMALL)
    # An interrupted third pair: a torn truth line and a stray partial image.
    with (out / "truth.jsonl").open("a") as f:
        f.write('{"pair_id": 2, "objects": [')
    (out / "left" / "000002.png.part").write_bytes(b"xx")
    calls = []
    write_dataset(out, 4, seed=11, config=SMALL, progress=lambda done, total: calls.append((done, total)))
    assert calls[0] == (2, 4) and calls[-1] == (4, 4)
    for name in ("truth.jsonl", "coco.json", "via.json", "left/000003.png", "right/000000.png"):
        assert (out / name).read_bytes() == (dataset / name).read_bytes(), name


def test_pairs_must_be_positive(tmp_path):
    with pytest.raises(SceneError, match="pairs must be ≥ 1, got 0"):
        write_dataset(tmp_path / "x", 0)


def test_an_unwritable_output_folder_is_one_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(SceneError, match=f"output folder {blocker / 'sub'} is not writable"):
        write_dataset(blocker / "sub", 1, config=SMALL)
    with pytest.raises(SceneError, match="exists and is not a folder"):
        write_dataset(blocker, 1, config=SMALL)


def test_resuming_with_another_seed_or_into_a_foreign_folder_is_refused(tmp_path):
    out = write_dataset(tmp_path / "d", 2, seed=1, config=SMALL)
    with pytest.raises(SceneError, match="written with seed 1, this run has seed 2"):
        write_dataset(out, 3, seed=2, config=SMALL)
    with pytest.raises(SceneError, match="another scene config \\(differing keys: blocks\\)"):
        write_dataset(out, 3, seed=1, config=SMALL.model_copy(update={"blocks": (1, 1)}))
    with pytest.raises(SceneError, match="already holds 2 pairs, more than the 1 asked for"):
        write_dataset(out, 1, seed=1, config=SMALL)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(SceneError, match="not empty and holds no synth.json"):
        write_dataset(foreign, 1, config=SMALL)


def test_a_corrupt_truth_line_in_the_middle_is_reported(tmp_path):
    out = write_dataset(tmp_path / "d", 2, seed=1, config=SMALL)
    lines = (out / "truth.jsonl").read_text().splitlines()
    (out / "truth.jsonl").write_text("{oops\n" + lines[1] + "\n")
    with pytest.raises(SceneError, match=r"truth.jsonl:1 is not valid JSON"):
        write_dataset(out, 3, seed=1, config=SMALL)


def test_the_truth_scores_perfectly_against_itself_in_cocoeval(dataset):
    """The annotations are well-formed for COCO evaluation: as detections they score AP = 1."""
    import contextlib
    import io

    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(dataset / "coco.json"))
        dets = [{**a, "score": 1.0} for a in gt.dataset["annotations"]]
        for kind in ("bbox", "segm"):
            ev = COCOeval(gt, gt.loadRes(dets), kind)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
            assert ev.stats[0] == pytest.approx(1.0), kind
