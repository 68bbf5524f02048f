"""The wheel builds, installs without its dependencies beside them, and its CLI works from it."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_builds_installs_and_runs(tmp_path):
    # no build isolation: setuptools comes from this environment, nothing is downloaded
    subprocess.run(
        [
            sys.executable,
            "-m",
            "build",
            "--wheel",
            "--no-isolation",
            "--outdir",
            str(tmp_path / "dist"),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (wheel,) = (tmp_path / "dist").glob("ravencam-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "ravencam/py.typed" in names and "ravencam/cli/app.py" in names
    assert not any(n.startswith("tests/") for n in names)
    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-index",
            "--target",
            str(site),
            str(wheel),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    env = dict(os.environ, PYTHONPATH=str(site))  # the installed wheel first, the dependencies after it
    where = subprocess.run(
        [sys.executable, "-c", "import ravencam; print(ravencam.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    ).stdout
    assert where.startswith(str(site))
    version = subprocess.run(
        [sys.executable, "-m", "ravencam", "--version"], env=env, capture_output=True, text=True, cwd=tmp_path
    )
    assert version.returncode == 0 and version.stdout.startswith("ravencam 0.")
    helped = subprocess.run(
        [sys.executable, "-m", "ravencam", "--help"], env=env, capture_output=True, text=True, cwd=tmp_path
    )
    assert helped.returncode == 0 and "propose" in helped.stdout
