"""Fixtures of the scene tests; helpers live in ``scene_helpers`` (a unique module name)."""

import pytest

from ravencam.config import StereoCamera


@pytest.fixture
def small_camera() -> StereoCamera:
    """A 320×180 camera: fast renders for tests that need no full-size image."""
    return StereoCamera().scaled(320, 180)
