"""`pip install ravencam` brings torch & co.; where they are missing anyway, commands say what to install."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from ravencam.dependencies import missing_dependency

ROOT = Path(__file__).resolve().parents[1]

# Run the CLI in a child process where torch, torchvision and pycocotools cannot be imported, as after
# `pip install --no-deps ravencam` (None in sys.modules makes `import torch` raise ModuleNotFoundError).
NO_TORCH = (
    "import sys\n"
    "for name in ('torch', 'torchvision', 'pycocotools'):\n"
    "    sys.modules[name] = None\n"
    "from ravencam.cli import main\n"
    "sys.argv = ['ravencam', *sys.argv[1:]]\n"
    "main()\n"
)


def test_the_perception_packages_are_core_dependencies():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    core = {dep.split(">")[0].split("=")[0].split("<")[0].strip().lower() for dep in project["dependencies"]}
    assert {"torch", "torchvision", "pycocotools", "pillow", "numpy", "opencv-python-headless"} <= core
    assert project["optional-dependencies"]["perception"] == []  # the old install line still works
    assert project["requires-python"] == ">=3.11"  # tomllib


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("pair")
    for eye in ("left", "right"):
        cv2.imwrite(str(root / f"{eye}.png"), np.zeros((720, 1280, 3), np.uint8))
    return root


@pytest.mark.parametrize(
    "args",
    [
        ["propose", "{root}/left.png", "{root}/right.png"],
        ["train", "{root}/none", "--out", "{root}/run"],
        ["export", "{root}/a.pt", "{root}/b.pt"],
        ["evaluate", "perception", "{root}/none", "-w", "{root}/a.pt"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_without_torch_a_command_that_needs_it_says_what_to_install(args, pair):
    argv = [a.format(root=pair) for a in args]
    res = subprocess.run(
        [sys.executable, "-c", NO_TORCH, *argv],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    errors = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert errors == [
        "error: this command needs torch, which cannot be imported here (import of torch halted; None in "
        "sys.modules); install ravencam's perception dependencies with `pip install torch torchvision "
        "pycocotools`"
    ], res.stderr
    assert "Traceback" not in res.stderr


def test_without_torch_the_commands_that_do_not_need_it_work():
    examples = ROOT / "examples"
    res = subprocess.run(
        [sys.executable, "-c", NO_TORCH, "propose", "-d", str(examples / "detections.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0 and res.stdout.startswith("zoom "), res.stderr
    res = subprocess.run([sys.executable, "-c", NO_TORCH, "config", "keys"], capture_output=True, text=True)
    assert res.returncode == 0 and "pairing.max_detections_per_eye" in res.stdout


def test_a_broken_install_is_recognised_by_where_it_fails(tmp_path):
    # a torch that is present but fails inside itself (a missing shared library) has no module name
    fake = tmp_path / "torch"
    fake.mkdir()
    (fake / "__init__.py").write_text(
        "raise ImportError('libtorch_cpu.so: cannot open shared object file')\n"
    )
    sys.path.insert(0, str(tmp_path))
    saved = sys.modules.pop("torch", None)
    try:
        with pytest.raises(ImportError) as info:
            import torch  # noqa: F401
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("torch", None)
        if saved is not None:
            sys.modules["torch"] = saved
    message = missing_dependency(info.value)
    assert message is not None and message.startswith(
        "this command needs torch, which cannot be imported here (libtorch_cpu.so: cannot open shared object file)"
    )
    assert missing_dependency(ImportError("no module named yaml", name="yaml")) is None
