"""Small cameras that keep rendering fast in tests: the same pinhole model at a quarter of HD720."""

from ravencam.config import StereoCamera

SMALL = StereoCamera(width=320, height=180, fx=175.0, fy=175.0, cx=160.0, cy=90.0)
# the same camera as `--set` options of the CLI
SMALL_SETS = [
    "camera.width=320",
    "camera.height=180",
    "camera.fx=175",
    "camera.fy=175",
    "camera.cx=160",
    "camera.cy=90",
]
