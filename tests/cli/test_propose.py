import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ravencam.cli import app

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, list(args))


def write(tmp_path, name, obj):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def test_example_proposal_line_and_json():
    res = run("propose", "-d", str(EXAMPLES / "detections.json"), "-p", str(EXAMPLES / "pose.json"))
    assert res.exit_code == 0, res.output
    assert res.output.startswith("zoom ") and "4 objects" in res.output
    res = run("propose", "-d", str(EXAMPLES / "detections.json"), "--json")
    out = json.loads(res.output)
    assert len(out["pairs"]) == 4 and out["unmatched"] == []
    assert {"centroid_uv_mm", "mean_radius_mm", "ring_mm", "band_mm", "tolerance_mm", "commands"} <= set(
        out["proposal"]
    )
    assert out["commands"] == out["proposal"]["commands"]


GOOD = {"label": "red_block", "score": 0.9, "box": [10, 10, 50, 40]}


@pytest.mark.parametrize(
    "payload, message",
    [
        ("{nope", "invalid JSON at line 1 column 2"),
        ({"left": []}, "missing field 'right'"),
        (
            {"left": [dict(GOOD, label="scalpel")], "right": []},
            "left[0].label: unknown label 'scalpel'; known: left_grasper",
        ),
        ({"left": [], "right": [dict(GOOD, box=[50, 10, 10, 40])]}, "right[0].box: x2 = 10 < x1 = 50"),
        (
            {"left": [dict(GOOD, box=[10, 10, 50, 10])], "right": []},
            "left[0].box: zero height (y1 = y2 = 10)",
        ),
        ({"left": [dict(GOOD, box=[10, 10, 50])], "right": []}, "left[0].box: expected a list of 4 numbers"),
        ({"left": [dict(GOOD, score=1.5)], "right": []}, "left[0].score: 1.5 must be a number in [0, 1]"),
        ({"left": [dict(GOOD, colour="red")], "right": []}, "left[0]: unknown field(s) ['colour']"),
        ([], "expected an object with 'left' and 'right' lists"),
    ],
)
def test_bad_detections_one_line_exit_2(tmp_path, payload, message):
    path = write(tmp_path, "dets.json", payload)
    res = run("propose", "-d", str(path))
    assert res.exit_code == 2
    assert message in res.output
    assert str(path) in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "pose, message",
    [
        (
            {"position_mm": [0, 0, 0], "optical_axis": [0, -1, 0]},
            "pose.json: optical_axis [0.0, -1.0, 0.0] has |n_y| = 1.000000 > 0.999",
        ),
        ({"position_mm": [0, 0], "optical_axis": [1, 0, 0]}, "position_mm: expected a list of 3 numbers"),
        ({"position_mm": [0, 0, 0], "optical_axis": [0, 0, 0]}, "optical_axis: must not be the zero vector"),
        ({"position_mm": [0, 0, 0]}, "missing field 'optical_axis'"),
        (
            {"position_mm": [0, 0, 0], "optical_axis": [1, 0, 0], "horizontal": [1, 0, 0]},
            "pose.json: horizontal [1.0, 0.0, 0.0] is parallel to optical_axis [1.0, 0.0, 0.0]",
        ),
    ],
)
def test_bad_pose(tmp_path, pose, message):
    res = run(
        "propose", "-d", str(EXAMPLES / "detections.json"), "-p", str(write(tmp_path, "pose.json", pose))
    )
    assert res.exit_code == 2
    assert message in res.output and "pose.json" in res.output


def test_missing_files_and_options(tmp_path):
    res = run("propose", "-d", str(tmp_path / "none.json"))
    assert res.exit_code == 2 and "none.json: detections file not found" in res.output
    res = run("propose", "-d", str(EXAMPLES / "detections.json"), "-p", str(tmp_path))
    assert res.exit_code == 2 and "is a folder, expected a pose JSON file" in res.output
    res = run("propose")
    assert res.exit_code == 2 and "--detections DETS.json" in res.output


def test_real_subprocess_error_has_no_traceback(tmp_path):
    path = write(tmp_path, "dets.json", {"left": [dict(GOOD, label="scalpel")], "right": []})
    proc = subprocess.run(
        [sys.executable, "-m", "ravencam", "propose", "-d", str(path)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: ") and "unknown label 'scalpel'" in proc.stderr
    assert "Traceback" not in proc.stderr
    ok = subprocess.run(
        [sys.executable, "-m", "ravencam", "propose", "-d", str(EXAMPLES / "detections.json")],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0 and ok.stdout.startswith("zoom ")


def test_settings_reach_propose_through_set_and_config(tmp_path):
    dets = str(EXAMPLES / "detections.json")
    default = json.loads(run("propose", "-d", dets, "--json").output)["proposal"]
    paper = json.loads(run("propose", "-d", dets, "--json", "--set", "preset=paper").output)["proposal"]
    assert (default["tilt"], paper["tilt"]) == ("none", "down")  # the paper's disk tolerance tilts
    cfg = tmp_path / "ravencam.toml"
    cfg.write_text("[control]\nring = 0.2\n")
    narrow = json.loads(run("propose", "-d", dets, "--json", "--config", str(cfg)).output)["proposal"]
    assert narrow["zoom"] == "out" and narrow["ring_mm"] == pytest.approx(default["ring_mm"] * 0.4)
    res = run("propose", "-d", dets, "--set", "control.rung=0.2")
    assert res.exit_code == 2 and "unknown setting 'control.rung'" in res.output


def _png(path, width=320, height=180, dtype="uint8", channels=3):
    import cv2
    import numpy as np

    shape = (height, width) if channels == 1 else (height, width, channels)
    img = (np.random.default_rng(0).random(shape) * (65535 if dtype == "uint16" else 255)).astype(dtype)
    assert cv2.imwrite(str(path), img)
    return path


SMALL = [
    "--set",
    "camera.width=320",
    "--set",
    "camera.height=180",
    "--set",
    "camera.fx=175",
    "--set",
    "camera.fy=175",
    "--set",
    "camera.cx=160",
    "--set",
    "camera.cy=90",
]


def test_images_through_a_model_and_annotation(tmp_path, tiny_checkpoint):
    left, right = _png(tmp_path / "l.png"), _png(tmp_path / "r.png", dtype="uint16", channels=1)
    out = tmp_path / "ann.png"
    res = run(
        "propose",
        str(left),
        str(right),
        "--weights",
        str(tiny_checkpoint),
        "--annotate",
        str(out),
        "--json",
        *SMALL,
    )
    assert res.exit_code == 0, res.output
    payload = json.loads(res.output)
    assert set(payload["detections"]) == {"left", "right"} and "proposal" in payload
    import cv2

    assert cv2.imread(str(out)).shape == (180, 640, 3)  # both eyes side by side


def test_images_of_another_size_scale_the_intrinsics_with_a_warning(tmp_path, tiny_checkpoint):
    left, right = _png(tmp_path / "l.png"), _png(tmp_path / "r.png")
    res = run(
        "propose", str(left), str(right), "--weights", str(tiny_checkpoint)
    )  # default camera: 1280 × 720
    assert res.exit_code == 0, res.output
    assert "warning: images are 320 × 180 px, the camera model 1280 × 720; intrinsics scaled" in res.output


def test_image_errors(tmp_path, tiny_checkpoint):
    left = _png(tmp_path / "l.png")
    w = str(tiny_checkpoint)
    cases = [
        (["propose", str(left)], "give the LEFT and RIGHT images"),
        (["propose", str(left), str(left), "-d", str(EXAMPLES / "detections.json")], "not both"),
        (
            ["propose", "-d", str(EXAMPLES / "detections.json"), "--annotate", "x.png"],
            "--annotate draws on the images",
        ),
        (["propose", str(left), str(tmp_path / "none.png"), "-w", w], "none.png: image file not found"),
        (["propose", str(left), str(left), "-w", str(tmp_path / "no.pt")], "no.pt: weights file not found"),
        (["propose", str(left), str(_png(tmp_path / "big.png", 400, 200)), "-w", w], "is 320 × 180 px but"),
        (["propose", str(left), str(left), "-w", w, "--calibration", str(tmp_path / "SN1.conf")], "SN1.conf"),
    ]
    (tmp_path / "empty.png").write_bytes(b"")
    cases.append(
        (["propose", str(left), str(tmp_path / "empty.png"), "-w", w], "empty.png: not a readable image")
    )
    for args, message in cases:
        res = run(*args)
        assert res.exit_code == 2, (args, res.output)
        assert message in res.output, (args, res.output)
        assert "Traceback" not in res.output


def test_images_without_weights_use_the_shipped_model_and_match_the_truth(tmp_path):
    """examples/synthetic-pair: one rendered pair (`ravencam synth examples/synthetic-pair --pairs 1
    --seed 109`), its truth and its pose (pose.json, from truth.jsonl)."""
    from ravencam.scene.dataset import read_truth
    from ravencam.scene.truth import truth_detections

    pair = EXAMPLES / "synthetic-pair"
    (entry,) = read_truth(pair / "truth.jsonl")
    dets = tmp_path / "truth-detections.json"
    dets.write_text(json.dumps(truth_detections(entry, block_points=False).to_json()))
    pose = pair / "pose.json"
    res = run(
        "propose",
        str(pair / entry["left_image"]),
        str(pair / entry["right_image"]),
        "--pose",
        str(pose),
        "--json",
    )
    assert res.exit_code == 0, res.output
    assert res.output.count("using the shipped model synthetic-mobilenet-v3.pt") == 1
    from_model = json.loads(res.output[res.output.index("{") :])
    from_truth = json.loads(run("propose", "--detections", str(dets), "--pose", str(pose), "--json").output)
    assert len(from_truth["pairs"]) >= 3 and abs(len(from_model["pairs"]) - len(from_truth["pairs"])) <= 1
    assert {k: from_model["proposal"][k] for k in ("zoom", "tilt", "pan")} == {
        k: from_truth["proposal"][k] for k in ("zoom", "tilt", "pan")
    }


def test_images_run_through_the_loops_detector_and_its_thresholds(tmp_path):
    """propose detects as the lockstep loop does (detector_for_loop): ``perception.min_score`` and, in
    ``left+match``, the one look's thresholds of each class reach the model."""
    pair = EXAMPLES / "synthetic-pair"
    images = [str(pair / "left" / "000000.jpg"), str(pair / "right" / "000000.jpg")]

    def left_scores(*settings):
        res = run("propose", *images, "--pose", str(pair / "pose.json"), "--json", *settings)
        assert res.exit_code == 0, res.output
        found = json.loads(res.output[res.output.index("{") :])["detections"]["left"]
        return [(d["label"], d["score"]) for d in found]

    loose, strict = (
        left_scores("--set", "perception.min_score=0.05"),
        left_scores("--set", "perception.min_score=0.98"),
    )
    assert len(strict) < len(loose) and min(score for _, score in strict) >= 0.98
    one_look = left_scores(
        "--set", "perception.min_score=0.98", "--set", "perception.stereo=left+match",
        "--set", "perception.one_look_min_score_block=0.05",
    )  # fmt: skip
    assert all(score >= 0.98 for label, score in one_look if label.endswith("grasper"))
    assert any(score < 0.98 for label, score in one_look if label.endswith("block"))


def test_a_grey_or_mixed_pair_is_warned_about(tmp_path, tiny_checkpoint):
    colour, grey = _png(tmp_path / "c.png"), _png(tmp_path / "g.png", channels=1)
    res = run("propose", str(grey), str(colour), "--weights", str(tiny_checkpoint), *SMALL)
    assert res.exit_code == 0 and f"warning: {grey} is grayscale but {colour} is in colour" in res.output
    res = run("propose", str(grey), str(grey), "--weights", str(tiny_checkpoint), *SMALL)
    assert res.exit_code == 0 and "are grayscale: the model was trained on colour" in res.output
    res = run("propose", str(colour), str(colour), "--weights", str(tiny_checkpoint), *SMALL)
    assert res.exit_code == 0 and "grayscale" not in res.output


def test_annotate_to_a_name_that_is_no_image_is_one_sentence(tmp_path, tiny_checkpoint):
    left, right = _png(tmp_path / "l.png"), _png(tmp_path / "r.png")
    res = run(
        "propose",
        str(left),
        str(right),
        "--weights",
        str(tiny_checkpoint),
        "--annotate",
        str(tmp_path / "x.notanimage"),
        *SMALL,
    )
    assert res.exit_code == 2 and "Traceback" not in res.output and "cv2" not in res.output
    assert (
        "x.notanimage" in res.output
        and ".notanimage is not an image format; name it .png or .jpg" in res.output
    )


def test_an_oversized_pair_is_refused_from_its_header_before_decoding(tmp_path, tiny_checkpoint):
    import struct
    import zlib

    # A PNG header of 8000×8000 px with no pixel data: decoding it would fail, so a refusal naming
    # the size and the setting proves the check read only the header.
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", 8000, 8000, 8, 2, 0, 0, 0)
    huge = tmp_path / "huge.png"
    huge.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", b"") + chunk(b"IEND", b""))
    res = run("propose", str(huge), str(huge), "-w", str(tiny_checkpoint))
    assert res.exit_code == 2
    assert "8000×8000 px (64.0 MP), more than limits.max_frame_megapixels = 20" in res.output
    assert "Traceback" not in res.output
    left = EXAMPLES / "synthetic-pair" / "left" / "000000.jpg"
    res = run(
        "propose",
        str(left),
        str(left),
        "-w",
        str(tiny_checkpoint),
        "--set",
        "limits.max_frame_megapixels=0.5",
    )
    assert (
        res.exit_code == 2
        and "1280×720 px (0.9 MP), more than limits.max_frame_megapixels = 0.5" in res.output
    )
