"""Fixtures of the survey tests; the hand-made truth set itself is in ``support.survey_data``."""

import json
from pathlib import Path

import pytest
from support.survey_data import BLOCKS_YZ, VOTES_CSV, truth_entry


@pytest.fixture
def truth_dir(tmp_path) -> Path:
    root = tmp_path / "truth"
    root.mkdir()
    (root / "truth.jsonl").write_text("".join(json.dumps(truth_entry(p)) + "\n" for p in BLOCKS_YZ))
    return root


@pytest.fixture
def votes_file(tmp_path) -> Path:
    path = tmp_path / "votes.csv"
    path.write_text(VOTES_CSV)
    return path
