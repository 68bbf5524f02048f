"""``ravencam evaluate control`` in-process: figures known by hand, perception sources, the plot and
every error a user can hit."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from support.survey_data import CAMERA, VOTES_CSV, detections_json, points_of
from typer.testing import CliRunner

from ravencam.cli import app

runner = CliRunner()


def run(*args):
    return runner.invoke(app, ["evaluate", "control", *map(str, args)])


def test_json_from_ground_truth(truth_dir, votes_file):
    res = run("--votes", votes_file, "--truth", truth_dir, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert list(out["sources"]) == ["truth"]
    zoom, tilt, pan = (out["sources"]["truth"][a] for a in ("zoom", "tilt", "pan"))
    assert zoom["labels"] == ["in", "out", "none"]
    assert zoom["rows_desired_cols_proposed"] == [[1, 0, 1], [0, 0, 0], [0, 1, 1]]
    assert tilt["rows_desired_cols_proposed"] == [[0, 0, 0], [1, 1, 0], [0, 0, 2]]
    assert pan["rows_desired_cols_proposed"] == [[0, 0, 0], [0, 1, 0], [1, 0, 1]]
    assert (zoom["kappa"], tilt["kappa"], pan["kappa"]) == pytest.approx((0.2, 0.6, 0.5))
    assert (pan["pairs"], pan["excluded_ties"]) == (3, 1)
    assert out["pairs_voted"] == 4 and out["raters"] == ["a", "b", "c", "d"]


def write_detections(folder, drop_green_in_pair0=True):
    folder.mkdir()
    for pid in range(4):
        dets = detections_json(points_of(pid))
        if pid == 0 and drop_green_in_pair0:
            dets = {eye: d[1:] for eye, d in dets.items()}  # perception missed the red block
        name = f"{pid:06d}.json" if pid % 2 == 0 else f"{pid}.json"  # both namings are accepted
        (folder / name).write_text(json.dumps(dets))
    return folder


def test_perception_from_a_detections_folder_and_the_plot(tmp_path, truth_dir, votes_file):
    dets = write_detections(tmp_path / "dets")
    png = tmp_path / "fig5.png"
    res = run("--votes", votes_file, "--truth", truth_dir, "--detections", dets, "--json", "--plot", png)
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    # Pair 0 from perception: one block at u = +55 mm, radius 0 → zoom in, pan right.
    assert out["pairs"][0]["proposed"] == {
        "perception": {"zoom": "in", "tilt": "none", "pan": "right"},
        "truth": {"zoom": "none", "tilt": "none", "pan": "none"},
    }
    zoom = out["sources"]["perception"]["zoom"]
    assert zoom["rows_desired_cols_proposed"] == [[2, 0, 0], [0, 0, 0], [0, 1, 1]]
    assert zoom["agreement"] == pytest.approx(0.75)
    # rows (2, 0, 2), columns (2, 1, 1): p_e = (4 + 0 + 2)/16; κ = (3/4 − 3/8)/(5/8) = 0.6
    assert zoom["kappa"] == pytest.approx(0.6)
    assert out["sources"]["truth"]["zoom"]["kappa"] == pytest.approx(0.2)
    image = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
    height, width = image.shape[:2]
    assert height == 3 * (height // 3) and width == 2 * (width // 2) and height > width  # 3 axes × 2 sources
    panel = {
        (row, col): image[
            row * height // 3 : (row + 1) * height // 3, col * width // 2 : (col + 1) * width // 2
        ]
        for row in range(3)
        for col in range(2)
    }

    def full_cells(p) -> float:
        """Pixels shaded as a whole row's share (a cell holding every vote of its desired command)."""
        return float(np.all(p == (8, 69, 148), axis=2).sum())

    cell = 72 * 72 * 0.8  # a cell, less its border and its text
    # zoom from perception, rows (in: 2 → in) and (none: 1 → out, 1 → none): one full cell;
    # zoom from truth, rows (1, 0, 1) and (0, 1, 1): none.
    assert cell < full_cells(panel[0, 0]) < 2 * cell and full_cells(panel[0, 1]) == 0
    # tilt (both sources): desired none → none 2 of 2.
    assert cell < full_cells(panel[1, 1]) < 2 * cell


def test_table_output_names_both_sources(tmp_path, truth_dir, votes_file):
    res = run(
        "--votes",
        votes_file,
        "--truth",
        truth_dir,
        "--detections",
        write_detections(tmp_path / "d"),
        "--plot",
        tmp_path / "f.png",
    )
    assert res.exit_code == 0, res.output
    assert "zoom from perception" in res.output and "desired \\ proposed" in res.output
    assert "pan from ground truth" in res.output
    assert "4 pairs, 4 raters" in res.output
    assert "50.0 %" in res.output and "0.20" in res.output  # truth zoom agreement and kappa
    assert f"confusion matrices drawn in {tmp_path / 'f.png'}" in res.output.replace("\n", "")


def test_config_settings_change_the_proposals(truth_dir, votes_file):
    """A wider pan/tilt tolerance (0.6 h_visible = 69 mm) leaves every centroid inside: no pan, no tilt."""
    res = run("--votes", votes_file, "--truth", truth_dir, "--json", "--set", "control.tolerance=0.6")
    assert res.exit_code == 0, res.output
    proposed = [p["proposed"]["truth"] for p in json.loads(res.output)["pairs"]]
    assert {p["tilt"] for p in proposed} == {p["pan"] for p in proposed} == {"none"}


def test_perception_from_weights(tmp_path, truth_dir, votes_file):
    """Real inference through a real (untrained, seeded) checkpoint on the truth set's images: it finds
    nothing above the score threshold, so every perception proposal is no move."""
    torch = pytest.importorskip("torch")
    from ravencam.config import DEFAULT_CLASSES
    from ravencam.perception.checkpoint import save_checkpoint
    from ravencam.perception.models import Preprocess, build_model

    torch.manual_seed(0)
    preprocess = Preprocess(min_size=CAMERA.height, max_size=CAMERA.width)
    kwargs = {"rpn_pre_nms_top_n_test": 100, "rpn_post_nms_top_n_test": 50}
    model = build_model("mobilenet_v3_fpn", len(DEFAULT_CLASSES.ids) + 1, preprocess=preprocess, **kwargs)
    ckpt = save_checkpoint(
        tmp_path / "tiny.pt",
        model,
        arch="mobilenet_v3_fpn",
        classes=DEFAULT_CLASSES,
        preprocess=preprocess,
        model_kwargs=kwargs,
    )
    for eye in ("left", "right"):
        (truth_dir / eye).mkdir()
        for pid in range(4):
            cv2.imwrite(
                str(truth_dir / eye / f"{pid:06d}.png"),
                np.full((CAMERA.height, CAMERA.width, 3), 90, np.uint8),
            )
    res = run("--votes", votes_file, "--truth", truth_dir, "--weights", ckpt, "--device", "cpu", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert [p["proposed"]["perception"] for p in out["pairs"]] == [
        {"zoom": "none", "tilt": "none", "pan": "none"}
    ] * 4
    assert out["sources"]["perception"]["zoom"]["rows_desired_cols_proposed"] == [
        [0, 0, 2],
        [0, 0, 0],
        [0, 0, 2],
    ]

    (truth_dir / "right" / "000000.png").unlink()
    res = run("--votes", votes_file, "--truth", truth_dir, "--weights", ckpt, "--device", "cpu")
    assert res.exit_code == 2
    assert f"error: {truth_dir / 'right' / '000000.png'}: cannot read the image of pair 0" in res.output


def error_of(*args) -> str:
    res = run(*args)
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error: ") and res.output.count("\n") == 1, res.output
    return res.output.strip()[len("error: ") :]


def test_usage_errors(tmp_path, truth_dir, votes_file):
    assert error_of("--truth", truth_dir) == (
        "give the raters' votes with --votes VOTES.csv and the pairs with --truth DATASET"
    )
    assert error_of(
        "--votes", votes_file, "--truth", truth_dir, "--detections", tmp_path, "--weights", "w.pt"
    ) == ("give perception as --detections DIR or as --weights CKPT, not both")
    assert (
        error_of("--votes", tmp_path / "no.csv", "--truth", truth_dir)
        == f"{tmp_path / 'no.csv'}: votes file not found"
    )
    assert error_of("--votes", votes_file, "--truth", tmp_path / "none") == (
        f"{tmp_path / 'none'}: truth set not found; give a dataset folder written by `ravencam synth`"
    )


def test_votes_errors_through_the_cli(tmp_path, truth_dir):
    votes = tmp_path / "v.csv"
    votes.write_text("pair_id,rater,zoom,pan\n0,a,in,left\n")
    assert error_of("--votes", votes, "--truth", truth_dir) == (
        f"{votes}: missing column(s) tilt; the header must name pair_id, rater, zoom, tilt, pan "
        "(it has: pair_id, rater, zoom, pan)"
    )
    votes.write_text("pair_id,rater,zoom,tilt,pan\n0,a,in,up,left\n0,b,in,sideways,left\n")
    assert error_of("--votes", votes, "--truth", truth_dir) == (
        f"{votes}:3: tilt is 'sideways'; allowed: up, down, none (none: no movement)"
    )
    votes.write_text(VOTES_CSV + "4,a,in,up,left\n12,a,in,up,left\n")
    assert error_of("--votes", votes, "--truth", truth_dir) == (
        f"{votes} has votes on pair(s) 4, 12 that {truth_dir} does not hold (it has pairs 0–3)"
    )


def test_detections_and_plot_errors(tmp_path, truth_dir, votes_file):
    common = ("--votes", votes_file, "--truth", truth_dir)
    assert error_of(*common, "--detections", tmp_path / "nope") == (
        f"{tmp_path / 'nope'}: detections folder not found; give a folder with one detections JSON per pair"
    )
    dets = write_detections(tmp_path / "dets")
    (dets / "3.json").unlink()
    assert error_of(*common, "--detections", dets) == (
        f"{dets}: no detections for pair 3 (expected 000003.json or 3.json)"
    )
    (dets / "3.json").write_text('{"left": [], "right": [{"label": "purple_block", "box": [0, 0, 5, 5]}]}')
    assert error_of(*common, "--detections", dets).startswith(
        f"{dets / '3.json'}: right[0].label: unknown label 'purple_block'"
    )
    (dets / "3.json").write_text('{"left": [], "right": []}')
    assert error_of(*common, "--plot", tmp_path / "fig.jpg") == (
        f"{tmp_path / 'fig.jpg'}: the plot is written as PNG; give a file name ending in .png"
    )
    assert error_of(*common, "--plot", tmp_path / "no" / "fig.png") == (
        f"{tmp_path / 'no' / 'fig.png'}: folder {tmp_path / 'no'} does not exist; "
        "create it or pick another plot path"
    )
    assert "control.nonsense" in error_of(*common, "--set", "control.nonsense=1")
