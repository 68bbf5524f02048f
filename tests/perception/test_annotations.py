"""VIA 1.x / 2.x / project and COCO loaders on hand-written files, every bad case with its message."""

from __future__ import annotations

import json
import re
import warnings

import cv2
import numpy as np
import pytest
from pycocotools import mask as mask_utils

from ravencam.config import ClassList, ObjectClass
from ravencam.errors import DatasetError
from ravencam.perception.annotations import DatasetWarning, load_annotations, load_coco, load_via

POLY = {"name": "polygon", "all_points_x": [10, 50, 50, 10], "all_points_y": [10, 10, 40, 40]}


@pytest.fixture()
def root(tmp_path):
    for name in ("a.png", "b.png"):
        cv2.imwrite(str(tmp_path / name), np.zeros((60, 80, 3), np.uint8))
    return tmp_path


def via2(*regions_per_image, names=("a.png", "b.png")):
    return {
        f"{n}123": {"filename": n, "size": 123, "regions": list(r), "file_attributes": {}}
        for n, r in zip(names, regions_per_image)
    }


def region(cls="left_grasper", shape=POLY, attr="class"):
    return {"shape_attributes": shape, "region_attributes": {attr: cls}}


def write(root, data, name="via.json"):
    (root / name).write_text(json.dumps(data))
    return root / name


def test_via2_export_polygon_and_rect(root):
    rect = {"name": "rect", "x": 5, "y": 6, "width": 10, "height": 20}
    ann = load_annotations(write(root, via2([region("Left Grasper"), region("red block", rect)], [])))
    assert ann.format == "via2" and len(ann) == 2
    first = ann.images[0]
    assert first.path == (root / "a.png").resolve()
    assert first.instances[0].label == "left_grasper"
    assert first.instances[0].polygons == ((10.0, 10.0, 50.0, 10.0, 50.0, 40.0, 10.0, 40.0),)
    assert first.instances[1].label == "red_block" and first.instances[1].rect == (5.0, 6.0, 15.0, 26.0)
    assert ann.images[1].instances == ()


def test_via1_export_regions_as_dict_in_numeric_order(root):
    data = {
        "a.png1": {
            "filename": "a.png",
            "size": 1,
            "file_attributes": {},
            "regions": {"10": region("green_block"), "2": region("red_block")},
        }
    }
    ann = load_via(write(root, data))
    assert ann.format == "via1"
    assert [i.label for i in ann.images[0].instances] == ["red_block", "green_block"]


def test_via2_project_file_and_checkbox_attribute(root):
    project = {
        "_via_settings": {},
        "_via_attributes": {},
        "_via_img_metadata": via2([region({"right_grasper": True, "left_grasper": False}, attr="type")]),
    }
    ann = load_annotations(write(root, project, "project.json"), class_attribute="type")
    assert ann.format == "via2-project"
    assert ann.images[0].instances[0].label == "right_grasper"


def test_dataset_folder_finds_its_annotation_file(root):
    write(root, via2([region()]))
    assert load_annotations(root).format == "via2"
    (root / "empty").mkdir()
    with pytest.raises(
        DatasetError, match=r"empty: no annotation file in this folder \(looked for coco.json, via.json\)"
    ):
        load_annotations(root / "empty")
    with pytest.raises(DatasetError, match=r"nowhere: no such annotation file or dataset folder"):
        load_annotations(root / "nowhere")


@pytest.mark.parametrize(
    "entry_region, message",
    [
        (region("scalpel"), r"region 0: unknown class 'scalpel'; known: left_grasper \(Left Grasper\)"),
        (region(shape={}), r"region 0: empty region \(no shape_attributes\)"),
        (
            {"shape_attributes": POLY, "region_attributes": {"name": "x"}},
            r"region 0: no region attribute 'class' holding the class \(attributes: \['name'\]",
        ),
        (
            region(shape={"name": "polygon", "all_points_x": [1, 2], "all_points_y": [1, 2]}),
            r"region 0: polygon has 2 points, needs at least 3",
        ),
        (
            region(shape={"name": "polygon", "all_points_x": [1, 2, 3], "all_points_y": [1, 2]}),
            r"region 0: polygon has 3 x and 2 y coordinates",
        ),
        (
            region(shape={"name": "polygon", "all_points_x": [1, "a", 3], "all_points_y": [1, 2, 3]}),
            r"region 0: polygon x must be a finite number, got 'a'",
        ),
        (
            region(shape={"name": "circle", "cx": 1, "cy": 1, "r": 3}),
            r"region 0: shape 'circle' is not supported",
        ),
        (
            region(shape={"name": "rect", "x": 1, "y": 1, "width": 0, "height": 3}),
            r"region 0: rect of size 0.0 × 3.0",
        ),
        (region(""), r"region 0: attribute 'class' is empty"),
        ("not a region", r"region 0: a region is an object, got str"),
    ],
)
def test_via_bad_regions_name_file_image_and_region(root, entry_region, message):
    file = write(root, via2([entry_region]))
    with pytest.raises(DatasetError, match=re.escape(str(file)) + r": image 'a.png', " + message):
        load_via(file)


def test_via_path_escaping_root_and_missing_image(root):
    (root / "sub").mkdir()
    file = write(root / "sub", via2([region()], names=["../a.png"]))
    with pytest.raises(DatasetError, match=r"image '../a.png': path escapes the dataset root"):
        load_via(file)
    file = write(root, via2([region()], names=["nothere.png"]))
    with pytest.raises(DatasetError, match=r"image 'nothere.png': image file .*nothere.png does not exist"):
        load_via(file)


def test_skip_bad_warns_and_counts(root):
    file = write(root, via2([region("scalpel")], [region("red_block")]))
    with pytest.warns(DatasetWarning, match=r"skipped: .*unknown class 'scalpel'"):
        ann = load_via(file, skip_bad=True)
    assert len(ann) == 1 and ann.images[0].file_name == "b.png"
    assert len(ann.skipped) == 1 and "region 0" in ann.skipped[0]


def test_malformed_json_names_line_and_column(root):
    (root / "via.json").write_text('{"a": [1, 2,,]}')
    with pytest.raises(
        DatasetError, match=r"via.json: not valid JSON \(Expecting value at line 1, column 13\)"
    ):
        load_annotations(root / "via.json")


def coco(images, annotations, categories=None):
    return {
        "images": images,
        "annotations": annotations,
        "categories": categories or [{"id": 1, "name": "Left Grasper"}, {"id": 2, "name": "red_block"}],
    }


def image(i=1, name="a.png", **kw):
    return {"id": i, "file_name": name, "width": 80, "height": 60, **kw}


def test_coco_polygons_rle_bbox_keypoints_and_pairs(root):
    mask = np.zeros((60, 80), np.uint8)
    mask[5:15, 20:30] = 1
    rle = mask_utils.encode(np.asfortranarray(mask))
    rle_str = {"size": [60, 80], "counts": rle["counts"].decode()}
    # uncompressed RLE: column-major run lengths starting with zeros
    flat = mask.flatten(order="F")
    runs, current, n = [], 0, 0
    for v in flat:
        if v != current:
            runs.append(n)
            current, n = v, 0
        n += 1
    runs.append(n)
    anns = [
        {
            "id": 1,
            "image_id": 1,
            "category_id": 1,
            "segmentation": [[10, 10, 50, 10, 50, 40]],
            "keypoints": [48, 12, 2],
            "iscrowd": 0,
        },
        {"id": 2, "image_id": 1, "category_id": 2, "segmentation": rle_str, "iscrowd": 0},
        {"id": 3, "image_id": 2, "category_id": 2, "segmentation": {"size": [60, 80], "counts": runs}},
        {"id": 4, "image_id": 2, "category_id": 1, "bbox": [1, 2, 3, 4], "tip": [3, 4]},
    ]
    ann = load_annotations(
        write(
            root,
            coco([image(eye="left", pair_id=7), image(2, "b.png", eye="right", pair_id=7)], anns),
            "coco.json",
        )
    )
    assert ann.format == "coco"
    a, b = ann.images
    assert (a.eye, a.pair_id, b.eye) == ("left", "7", "right")
    assert a.instances[0].label == "left_grasper" and a.instances[0].point == (48.0, 12.0)
    assert a.instances[1].rle == rle_str
    assert b.instances[0].rle["counts"] == runs
    assert b.instances[1].rect == (1.0, 2.0, 4.0, 6.0) and b.instances[1].point == (3.0, 4.0)


@pytest.mark.parametrize(
    "ann, message",
    [
        ({"category_id": 9, "segmentation": [[1, 1, 5, 1, 5, 5]]}, r"category_id 9 is not in 'categories'"),
        ({"category_id": 1, "segmentation": [[1, 1, 5, 1]]}, r"polygon 0 has 2 points, needs at least 3"),
        (
            {"category_id": 1, "segmentation": [[1, 1, 5, 1, 5]]},
            r"polygon 0 must be a flat list of x, y pairs",
        ),
        (
            {"category_id": 1, "segmentation": {"size": [10, 10], "counts": "abc"}},
            r"RLE size \[10, 10\] differs from the image's \[height, width\] \[60, 80\]",
        ),
        (
            {"category_id": 1, "segmentation": {"size": [60, 80], "counts": [5, 5]}},
            r"RLE counts must be non-negative integers summing to 4800",
        ),
        ({"category_id": 1, "segmentation": []}, r"empty or malformed segmentation"),
    ],
)
def test_coco_bad_annotations(root, ann, message):
    file = write(root, coco([image()], [{"id": 5, "image_id": 1, **ann}]), "coco.json")
    with pytest.raises(DatasetError, match=r"coco.json: image 'a.png', annotation id 5: " + message):
        load_coco(file)


def test_coco_unknown_class_image_reference_size_and_missing_file(root):
    cats = [{"id": 1, "name": "needle"}]
    file = write(
        root,
        coco([image()], [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 1, 2, 2]}], cats),
        "coco.json",
    )
    with pytest.raises(DatasetError, match=r"unknown class 'needle'; known: left_grasper"):
        load_coco(file)
    file = write(root, coco([image()], [{"id": 3, "image_id": 42, "category_id": 1}]), "coco.json")
    with pytest.raises(
        DatasetError, match=r"annotation 0 \(id 3\) refers to image_id 42, which is not in 'images'"
    ):
        load_coco(file)
    file = write(root, coco([{"id": 1, "file_name": "a.png", "width": 0, "height": 60}], []), "coco.json")
    with pytest.raises(DatasetError, match=r"width and height must be positive integers, got 0 × 60"):
        load_coco(file)
    file = write(root, coco([image(name="/etc/passwd")], []), "coco.json")
    with pytest.raises(DatasetError, match=r"image '/etc/passwd': path escapes the dataset root"):
        load_coco(file)
    box = {"id": 1, "image_id": 2, "category_id": 2, "bbox": [1, 1, 20, 20]}
    file = write(root, coco([image(name="gone.png"), image(2, "b.png")], [box]), "coco.json")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ann = load_coco(file, skip_bad=True)
    assert [im.file_name for im in ann.images] == ["b.png"] and len(ann.skipped) == 1
    assert any(issubclass(w.category, DatasetWarning) for w in caught)


def test_custom_class_list(root):
    classes = ClassList(classes=(ObjectClass(id="needle", name="Needle", group="needle"),))
    file = write(root, via2([region("Needle")]))
    assert load_via(file, classes=classes).images[0].instances[0].label == "needle"


# --- shapes outside their image, empty files, repeated ids, huge images ----------------------------------


def test_a_via_polygon_wholly_outside_its_image_is_refused_or_skipped(root):
    outside = {"name": "polygon", "all_points_x": [100, 140, 120], "all_points_y": [10, 10, 40]}
    file = write(root, via2([region("red_block"), region("left_grasper", outside)], [region("red_block")]))
    with pytest.raises(DatasetError) as err:
        load_via(file)
    assert str(err.value) == (
        f"{file}: image 'a.png', region 1: polygon lies wholly outside the 80 × 60 image "
        "(x 100 to 140, y 10 to 40)"
    )
    with pytest.warns(DatasetWarning, match=r"skipped: .*region 1: polygon lies wholly outside"):
        ann = load_via(file, skip_bad=True)
    assert [im.file_name for im in ann.images] == ["b.png"] and len(ann.skipped) == 1


def test_a_coco_polygon_or_box_wholly_outside_is_refused_and_a_partly_outside_one_kept(root):
    inside = {"id": 1, "image_id": 1, "category_id": 2, "segmentation": [[70, 50, 90, 50, 90, 70]]}  # partly
    outside = {"id": 2, "image_id": 1, "category_id": 2, "segmentation": [[10, 61, 20, 61, 20, 70]]}
    assert len(load_coco(write(root, coco([image()], [inside]), "coco.json")).images[0].instances) == 1
    file = write(root, coco([image()], [inside, outside]), "coco.json")
    with pytest.raises(
        DatasetError,
        match=re.escape(
            "image 'a.png', annotation id 2: polygon lies wholly outside the 80 × 60 image (x 10 to 20, y 61 to 70)"
        ),
    ):
        load_coco(file)
    box = {"id": 3, "image_id": 1, "category_id": 2, "bbox": [-30, 5, 20, 10]}
    with pytest.raises(
        DatasetError, match=r"annotation id 3: box lies wholly outside the 80 × 60 image \(x -30 to -10"
    ):
        load_coco(write(root, coco([image()], [inside, box]), "coco.json"))


def test_a_file_without_annotations_is_refused(root):
    file = write(root, coco([image(), image(2, "b.png")], []), "coco.json")
    with pytest.raises(DatasetError) as err:
        load_annotations(file)
    assert str(err.value) == (
        f"{file}: no annotated object in its 2 usable image(s); a detector can neither learn from it nor be "
        "scored on it"
    )
    with pytest.raises(DatasetError, match=r"via.json: no annotated object in its 2 usable image\(s\)"):
        load_annotations(write(root, via2([], [])))


def test_train_refuses_a_coco_file_without_annotations(root, tmp_path):
    from typer.testing import CliRunner

    from ravencam.cli import app

    file = write(root, coco([image()], []), "coco.json")
    res = CliRunner().invoke(app, ["train", str(file), "--out", str(tmp_path / "run"), "--init", "none"])
    assert res.exit_code == 2 and "no annotated object in its 1 usable image(s)" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def test_a_repeated_coco_image_id_is_reported_as_such(root):
    ann = {"id": 1, "image_id": 1, "category_id": 2, "bbox": [1, 1, 20, 20]}
    file = write(root, coco([image(), image(1, "b.png")], [ann]), "coco.json")
    with pytest.raises(DatasetError) as err:
        load_coco(file)
    assert str(err.value) == (
        f"{file}: image id 1 is used by 2 images ('a.png', 'b.png'); COCO image ids must be unique"
    )


def test_an_image_beyond_the_frame_limit_is_refused(root):
    from ravencam.config import InputLimits

    ann = {"id": 1, "image_id": 1, "category_id": 2, "bbox": [1, 1, 20, 20]}
    big = {"id": 1, "file_name": "a.png", "width": 9000, "height": 9000}
    file = write(root, coco([big], [ann]), "coco.json")
    with pytest.raises(
        DatasetError,
        match=re.escape(
            "image 'a.png': the image is 9000×9000 px (81.0 MP), more than limits.max_frame_megapixels = 20 allows"
        ),
    ):
        load_coco(file, check_images=False)
    tiny = InputLimits(max_frame_megapixels=0.001)  # a.png on disk is 80 × 60 = 0.0048 MP
    with pytest.raises(DatasetError, match=r"image 'a.png': the image is 80×60 px \(0.0 MP\), more than"):
        load_via(write(root, via2([region("red_block")])), limits=tiny)
