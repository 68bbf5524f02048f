import os

import pytest


@pytest.fixture(autouse=True)
def clean_environment(monkeypatch, tmp_path):
    """No RAVENCAM_* variable of the caller's shell and no ./ravencam.toml leak into a test."""
    for name in list(os.environ):
        if name.upper().startswith("RAVENCAM_"):
            monkeypatch.delenv(name)
    monkeypatch.chdir(tmp_path)
