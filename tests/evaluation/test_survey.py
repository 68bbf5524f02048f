"""The survey evaluation as a library: votes, majorities, the truth reader, matrices known by hand."""

from __future__ import annotations

import numpy as np
import pytest
from support.survey_data import CAMERA, PROPOSED, VOTES_CSV

from ravencam.config import Settings
from ravencam.errors import InputError
from ravencam.evaluation.survey import (
    desired_moves,
    evaluate_survey,
    load_truth_set,
    load_votes,
    parse_votes,
    propose_pairs,
)


def test_votes_parse_case_insensitively_with_extra_columns_and_blank_lines():
    votes = parse_votes(
        "Timestamp, PAIR_ID ,rater,zoom,tilt,pan\n\n2024-01-01,007,ann, IN ,Down,none\n", "v.csv"
    )
    assert len(votes) == 1
    v = votes[0]
    assert (v.pair_id, v.rater, v.zoom, v.tilt, v.pan, v.line) == (7, "ann", "in", "down", "none", 3)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", "v.csv: empty; expected a header line pair_id,rater,zoom,tilt,pan and one line per vote"),
        (
            "pair_id,rater,zoom\n0,a,in\n",
            (
                "v.csv: missing column(s) tilt, pan; the header must name pair_id, rater, zoom, tilt, pan "
                "(it has: pair_id, rater, zoom)"
            ),
        ),
        ("pair_id,rater,zoom,tilt,pan\n", "v.csv: holds a header but no votes"),
        ("pair_id,rater,zoom,tilt,pan\n0,a,in,up\n", "v.csv:2: 4 field(s), the header has 5"),
        (
            "pair_id,rater,zoom,tilt,pan\nfirst,a,in,up,left\n",
            "v.csv:2: pair_id 'first' is not a pair number of the truth set (0, 1, 2, …)",
        ),
        (
            "pair_id,rater,zoom,tilt,pan\n-1,a,in,up,left\n",
            "v.csv:2: pair_id '-1' is not a pair number of the truth set (0, 1, 2, …)",
        ),
        ("pair_id,rater,zoom,tilt,pan\n0, ,in,up,left\n", "v.csv:2: rater is empty; name who voted"),
        (
            "pair_id,rater,zoom,tilt,pan\n0,a,closer,up,left\n",
            "v.csv:2: zoom is 'closer'; allowed: in, out, none (none: no movement)",
        ),
        (
            "pair_id,rater,zoom,tilt,pan\n0,a,in,left,left\n",
            "v.csv:2: tilt is 'left'; allowed: up, down, none (none: no movement)",
        ),
        (
            "pair_id,rater,zoom,tilt,pan\n0,a,in,up,\n",
            "v.csv:2: pan is empty; allowed: left, right, none (none: no movement)",
        ),
        (
            "pair_id,rater,zoom,tilt,pan\n0,a,in,up,left\n1,a,in,up,left\n00,a,out,up,left\n",
            "v.csv:4: rater 'a' voted on pair 0 already on line 2",
        ),
    ],
)
def test_vote_errors(text, expected):
    with pytest.raises(InputError) as err:
        parse_votes(text, "v.csv")
    assert str(err.value) == expected


def test_votes_file_errors(tmp_path):
    with pytest.raises(InputError, match="votes file not found"):
        load_votes(tmp_path / "none.csv")
    with pytest.raises(InputError, match="is a folder, expected a votes CSV file"):
        load_votes(tmp_path)
    bom = tmp_path / "bom.csv"
    bom.write_bytes("\ufeffpair_id,rater,zoom,tilt,pan\n0,a,in,up,left\n".encode())
    assert load_votes(bom)[0].pair_id == 0


def test_desired_moves_counts_and_ties():
    desired = desired_moves(parse_votes(VOTES_CSV))
    assert list(desired) == [0, 1, 2, 3]
    assert {p: (m.desired["zoom"], m.desired["tilt"], m.desired["pan"]) for p, m in desired.items()} == {
        0: ("in", "none", None),
        1: ("in", "none", "right"),
        2: ("none", "down", "none"),
        3: ("none", "down", "none"),
    }
    assert desired[1].counts["zoom"] == {"in": 2, "out": 1, "none": 1}
    assert desired[0].raters == 4


def test_truth_set_reader_gives_the_known_proposals(truth_dir):
    pairs = load_truth_set(truth_dir)
    assert list(pairs) == [0, 1, 2, 3]
    assert pairs[2].camera == CAMERA and pairs[2].left_image == truth_dir / "left" / "000002.png"
    assert [d.label for d in pairs[0].detections.left] == ["red_block", "green_block"]
    proposals = propose_pairs({p: t.detections for p, t in pairs.items()}, pairs, Settings())
    assert {p: (q.zoom, q.tilt, q.pan) for p, q in proposals.items()} == PROPOSED
    assert load_truth_set(truth_dir / "truth.jsonl").keys() == pairs.keys()  # the file itself works too


def test_matrices_agreement_and_kappa_by_hand(truth_dir):
    pairs = load_truth_set(truth_dir)
    votes = parse_votes(VOTES_CSV)
    desired = desired_moves(votes)
    proposals = propose_pairs({p: pairs[p].detections for p in desired}, pairs, Settings())
    result = evaluate_survey(desired, {"truth": proposals}, (v.rater for v in votes))
    zoom, tilt, pan = (result.results["truth"][a] for a in ("zoom", "tilt", "pan"))
    np.testing.assert_array_equal(zoom.matrix, [[1, 0, 1], [0, 0, 0], [0, 1, 1]])
    np.testing.assert_array_equal(tilt.matrix, [[0, 0, 0], [1, 1, 0], [0, 0, 2]])
    np.testing.assert_array_equal(pan.matrix, [[0, 0, 0], [0, 1, 0], [1, 0, 1]])
    assert (zoom.agreement, tilt.agreement, pan.agreement) == pytest.approx((0.5, 0.75, 2 / 3))
    assert (zoom.kappa, tilt.kappa, pan.kappa) == pytest.approx((0.2, 0.6, 0.5))
    assert (zoom.excluded_ties, pan.excluded_ties, pan.pairs) == (0, 1, 3)
    assert result.raters == ("a", "b", "c", "d")
    assert result.inter_rater_kappa["zoom"] == pytest.approx(1 / 81)
    doc = result.to_json()
    assert doc["pairs"][0] == {
        "pair_id": 0,
        "votes": {
            "zoom": {"in": 3, "out": 0, "none": 1},
            "tilt": {"up": 0, "down": 0, "none": 4},
            "pan": {"left": 2, "right": 2, "none": 0},
        },
        "desired": {"zoom": "in", "tilt": "none", "pan": None},
        "proposed": {"truth": {"zoom": "none", "tilt": "none", "pan": "none"}},
    }


def test_inter_rater_kappa_needs_equal_rater_counts():
    votes = parse_votes("pair_id,rater,zoom,tilt,pan\n0,a,in,up,left\n0,b,in,up,left\n1,a,out,up,left\n")
    result = evaluate_survey(desired_moves(votes), {})
    assert result.inter_rater_kappa == {"zoom": None, "tilt": None, "pan": None}


def test_truth_set_errors(tmp_path, truth_dir):
    with pytest.raises(InputError) as err:
        load_truth_set(tmp_path / "nowhere")
    assert str(err.value) == (
        f"{tmp_path / 'nowhere'}: truth set not found; give a dataset folder written by `ravencam synth`"
    )
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError) as err:
        load_truth_set(tmp_path / "empty")
    assert str(err.value) == (
        f"{tmp_path / 'empty'}: no truth.jsonl there; give a dataset folder written by "
        "`ravencam synth` (or its truth.jsonl)"
    )
    (tmp_path / "empty" / "truth.jsonl").write_text("")
    with pytest.raises(InputError, match="truth.jsonl: holds no pairs"):
        load_truth_set(tmp_path / "empty")
    bad = tmp_path / "bad.jsonl"
    bad.write_text(
        '{"pair_id": 0, "pose": {"position_mm": [0, 0, 0], "optical_axis": [1, 0, 0]}, '
        '"objects": [{"label": "red_block", "left": {"box": [1, 2, 3, 4]}}]}\n'
    )
    with pytest.raises(InputError) as err:
        load_truth_set(bad)
    assert (
        str(err.value)
        == f"{bad}: pair 0: objects[0] lacks 'centre_px' (label, left/right with box and centre_px)"
    )
    bad.write_text('{"pair_id": 0, "objects": []}\n')
    with pytest.raises(InputError, match=r"bad.jsonl: pair 0: missing field 'pose'"):
        load_truth_set(bad)
    bad.write_text(
        '{"pair_id": 0, "pose": {"position_mm": [0, 0], "optical_axis": [1, 0, 0]}, "objects": []}\n'
    )
    with pytest.raises(
        InputError, match=r"bad.jsonl: pair 0: pose: position_mm: expected a list of 3 numbers"
    ):
        load_truth_set(bad)


def test_reads_what_the_synth_writer_writes(tmp_path):
    """The truth reader against ravencam.scene's own dataset writer: the detections it derives are
    each eye's visible objects, with the exact projected reference point, as the in-memory truth says."""
    from ravencam.scene import Renderer, SceneConfig, pair_truth
    from ravencam.scene.dataset import render_pair, write_dataset

    config = SceneConfig(camera=CAMERA.scaled(160, 90))
    root = write_dataset(tmp_path / "synth", pairs=3, seed=11, config=config)
    pairs = load_truth_set(root)
    renderer = Renderer(config.camera)
    for pid in range(3):
        scene, render = render_pair(renderer, config, 11, pid)
        truth = pair_truth(scene, render)
        for eye in ("left", "right"):
            seen = [o for o in truth.objects if o.eye(eye).box is not None]
            got = getattr(pairs[pid].detections, eye)
            assert [d.label for d in got] == [o.label for o in seen]
            for d, o in zip(got, seen, strict=True):
                assert d.point == pytest.approx(o.eye(eye).centre_px)
                assert d.box == pytest.approx(o.eye(eye).box)
        assert pairs[pid].camera == config.camera
        np.testing.assert_allclose(pairs[pid].pose.position_mm, render.pose.position_mm)
