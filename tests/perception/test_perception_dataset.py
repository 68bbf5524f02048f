"""The torch Dataset: torchvision's target format, masks rasterised from every shape kind."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from ravencam.config import DEFAULT_CLASSES
from ravencam.errors import DatasetError
from ravencam.perception.annotations import Instance, load_annotations
from ravencam.perception.augment import Augment
from ravencam.perception.dataset import DetectionDataset, collate, instance_mask, read_rgb


def test_targets_in_torchvision_format(shapes_data):
    train_file, _ = shapes_data
    ds = DetectionDataset(load_annotations(train_file))
    image, target = ds[0]
    assert (
        image.dtype == torch.float32 and image.shape == (3, 120, 160) and 0 <= image.min() <= image.max() <= 1
    )
    n = len(target["labels"])
    assert n >= 4 and target["boxes"].shape == (n, 4) and target["boxes"].dtype == torch.float32
    assert target["masks"].shape == (n, 120, 160) and target["masks"].dtype == torch.uint8
    assert target["labels"].dtype == torch.int64 and set(target["labels"].tolist()) <= {1, 2, 3, 4}
    assert target["points"].shape == (n, 2)
    graspers = target["labels"] <= 2
    assert torch.isfinite(target["points"][graspers]).all() and torch.isnan(target["points"][~graspers]).all()
    b = target["boxes"]
    assert (b[:, 2] > b[:, 0]).all() and (b[:, 3] > b[:, 1]).all()
    images, targets = collate([ds[0], ds[1]])
    assert len(images) == len(targets) == 2


def test_augmented_items_stay_consistent(shapes_data):
    ds = DetectionDataset(
        load_annotations(shapes_data[0]), augment=Augment(DEFAULT_CLASSES, affine_p=1.0), seed=5
    )
    for epoch in range(3):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            _, t = ds[i]
            for m, box in zip(t["masks"], t["boxes"]):
                ys, xs = torch.nonzero(m, as_tuple=True)
                assert box.tolist() == [
                    xs.min().item(),
                    ys.min().item(),
                    xs.max().item() + 1,
                    ys.max().item() + 1,
                ]


def test_masks_from_polygon_rle_and_rect():
    poly = Instance("red_block", polygons=((2.0, 2.0, 12.0, 2.0, 12.0, 8.0, 2.0, 8.0),))
    assert instance_mask(poly, 10, 16).sum() == pytest.approx(60, abs=12)
    rect = Instance("red_block", rect=(1.0, 2.0, 5.0, 4.0))
    m = instance_mask(rect, 10, 16)
    assert m.sum() == 8 and m[2:4, 1:5].all()
    runs = Instance("red_block", rle={"size": [10, 16], "counts": [12, 3, 145]})
    m = instance_mask(runs, 10, 16)
    assert m.sum() == 3 and m[2:5, 1].all()  # column-major: rows 2..4 of column 1


def test_read_rgb_handles_gray_16_bit_alpha_and_bad_files(tmp_path):
    gray = np.full((4, 5), 100, np.uint8)
    cv2.imwrite(str(tmp_path / "g.png"), gray)
    assert read_rgb(tmp_path / "g.png").shape == (4, 5, 3)
    cv2.imwrite(str(tmp_path / "d.png"), np.full((4, 5, 3), 65535, np.uint16))
    assert read_rgb(tmp_path / "d.png").max() == 255
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 5, 4), np.uint8))
    assert read_rgb(tmp_path / "a.png").shape == (4, 5, 3)
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"bad.png: cannot read the image"):
        read_rgb(tmp_path / "bad.png")


def test_image_size_must_match_the_annotation(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((30, 40, 3), np.uint8))
    (tmp_path / "coco.json").write_text(
        json.dumps(
            {
                "images": [{"id": 1, "file_name": "a.png", "width": 80, "height": 60}],
                "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 1, 5, 5]}],
                "categories": [{"id": 1, "name": "red_block"}],
            }
        )
    )
    with pytest.raises(
        DatasetError, match=r"image 'a.png': the image is 40 × 30 px but the annotations say 80 × 60"
    ):
        load_annotations(tmp_path)  # read from the image's header when the file is loaded
    ds = DetectionDataset(load_annotations(tmp_path, check_images=False))
    with pytest.raises(DatasetError, match=r"a.png: image is 40 × 30 px but the annotations say 80 × 60"):
        ds[0]


def test_an_image_without_objects_gives_empty_targets(shapes_data, tmp_path):
    # a rendered scene can show no object (all outside the view): training must take it as background
    train_file, _ = shapes_data
    coco = json.loads(train_file.read_text())
    first = coco["images"][0]["id"]
    coco["annotations"] = [a for a in coco["annotations"] if a["image_id"] != first]
    path = train_file.parent / "no-objects.json"
    path.write_text(json.dumps(coco))
    annotations = load_annotations(path)
    for augment in (None, Augment(annotations.classes)):
        image, target = DetectionDataset(annotations, augment=augment)[0]
        assert image.shape == (3, 120, 160)
        assert target["boxes"].shape == (0, 4) and target["labels"].shape == (0,)
        assert target["masks"].shape == (0, 120, 160) and target["points"].shape == (0, 2)
