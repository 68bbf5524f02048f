"""The loop's detector in a process of its own: the same detections as here, its errors raised here, and
its process ended with it (tests/pipeline/test_perceiver.py: the perceiver closes it) or with the loop."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from ravencam.config.loader import settings_from_options
from ravencam.errors import CheckpointError, PerceptionError
from ravencam.perception.detector import cpu_has_bf16
from ravencam.perception.int8 import int8_available
from ravencam.pipeline.detect_process import DetectProcess
from ravencam.pipeline.perceiver import backbone_compiled, detector_for_loop, stereo_detect
from ravencam.sources import StereoFrame


def _label(settings) -> str:
    """The precision part of the loop's label on this machine (auto: docs/closed-loop.md)."""
    precision = "bfloat16" if cpu_has_bf16() else "int8" if int8_available() else "float32"
    compiled = backbone_compiled(settings, "cpu", precision, lockstep=False)
    return precision + (", compiled" if compiled else "")


def _frame(tiny_run, k: int = 0) -> StereoFrame:
    images = tiny_run.train_file.parent / "images"
    left, right = (cv2.imread(str(images / f"{i:03d}.png"))[:, :, ::-1].copy() for i in (2 * k, 2 * k + 1))
    return StereoFrame(left, right, 0.5, 0, "test")


def test_the_detector_process_gives_the_detections_made_here_and_ends_when_closed(tiny_run):
    weights = tiny_run.out / "best.pt"
    # eager: a compile costs ~10 s a process (tests/perception/test_compile.py compiles)
    settings = settings_from_options(
        None, ["perception.stereo=both", "perception.compile=off"], env={}
    ).settings
    frame = _frame(tiny_run)
    threads = torch.get_num_threads()
    here = stereo_detect(detector_for_loop(weights, settings), settings)(frame)
    with DetectProcess(weights, settings, threads=threads) as process:
        assert process.device == "cpu"
        assert process.precision == _label(settings)
        there = process(frame)
        assert process(_frame(tiny_run, 1)) is not None  # it keeps answering
    assert [d.label for d in there.left] == [d.label for d in here.left]
    assert [d.label for d in there.right] == [d.label for d in here.right]
    if here.left:
        np.testing.assert_allclose([d.box for d in there.left], [d.box for d in here.left], atol=1e-3)
    assert not process.alive
    with pytest.raises(PerceptionError, match=r"detector process: used after close\(\)"):
        process(frame)
    process.close()  # twice is fine


def test_a_file_that_is_no_checkpoint_is_refused_by_the_detector_process_with_its_name(tmp_path):
    bad = tmp_path / "weights.pt"
    torch.save({"format": "something else"}, bad)
    settings = settings_from_options(None, [], env={}).settings
    with pytest.raises(
        CheckpointError, match=r"weights\.pt: not a ravencam checkpoint \(format 'something else'"
    ):
        DetectProcess(bad, settings)


def test_the_real_time_loop_with_its_detector_in_a_process_loads_no_torch_and_a_killed_loop_leaves_no_traceback(
    tiny_run,
):
    """The loop's process asks the child for its device and precision instead of loading torch itself
    (seconds at start and hundreds of MB that the loop never uses). Then the loop is killed (SIGKILL, a
    crash) while its detector works: the child's answer meets a closed pipe, and the child ends at once,
    with no traceback in the terminal the loop ran in."""
    import subprocess
    import sys

    image = tiny_run.train_file.parent / "images" / "000.png"
    code = (
        "import os, signal, sys, cv2\n"
        "from ravencam.config.loader import settings_from_options\n"
        "from ravencam.pipeline.perceiver import loop_perceiver\n"
        "options = ['perception.stereo=left+match', 'perception.compile=off']\n"
        "settings = settings_from_options(None, options, env={}).settings\n"
        f"perceive, label = loop_perceiver({str(tiny_run.out / 'best.pt')!r}, settings, lockstep=False)\n"
        "print(label, 'torch' in sys.modules, flush=True)\n"
        f"left = cv2.imread({str(image)!r})\n"
        "perceive.worker.detect._outbox.send((left, left, 0.5, ()))  # a frame whose answer no one reads\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    # the child inherits the loop's stderr: run() returns once the child has ended too and closed it
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    settings = settings_from_options(None, ["perception.compile=off"], env={}).settings
    assert out.stdout.strip() == f"model best.pt (left+match, {_label(settings)}) False", (
        out.stdout + out.stderr
    )
    assert out.returncode == -9
    assert "Traceback" not in out.stderr and "Error" not in out.stderr, out.stderr
