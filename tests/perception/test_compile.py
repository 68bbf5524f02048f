"""The backbone through torch.compile (``Detector.compile``): the eager network's detections, and the
eager network again, said once, where compiling fails."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from ravencam.perception.detector import CompiledBackbone, Detector, cpu_has_bf16
from ravencam.pipeline.perceiver import _precision_of


def _image(tiny_run) -> np.ndarray:
    path = tiny_run.train_file.parent / "images" / "000.png"
    return cv2.imread(str(path))[:, :, ::-1].copy()


def test_the_compiled_backbone_finds_what_the_eager_one_finds(tiny_run):
    weights = tiny_run.out / "best.pt"
    image = _image(tiny_run)
    eager = Detector.from_checkpoint(weights, score_thresh=0.05)
    compiled = Detector.from_checkpoint(weights, score_thresh=0.05)
    said: list[str] = []
    compiled.compile(log=said.append)
    assert isinstance(compiled.model.backbone, CompiledBackbone)
    expected, got = eager.detect([image])[0], compiled.detect([image])[0]
    assert compiled.compiled and not eager.compiled and said == []
    assert expected, "the tiny model found nothing to compare"
    assert [d.label for d in got] == [d.label for d in expected]
    np.testing.assert_allclose([d.box for d in got], [d.box for d in expected], atol=0.5)
    np.testing.assert_allclose([d.score for d in got], [d.score for d in expected], atol=1e-3)
    assert (_precision_of(compiled), _precision_of(eager)) == (
        "float32, compiled",
        "float32",
    )  # the run's label
    compiled.compile()  # twice: still one wrapper
    assert isinstance(compiled.model.backbone.eager, torch.nn.Module)
    assert not isinstance(compiled.model.backbone.eager, CompiledBackbone)
    # once it has run, an input the network cannot take fails as the eager network fails
    with pytest.raises(RuntimeError):
        compiled.model.backbone(torch.zeros(1, 5, 64, 64))
    assert compiled.compiled


@pytest.mark.skipif(
    not torch.cuda.is_available() and not cpu_has_bf16(),
    reason="this CPU emulates bfloat16 (no AVX512-BF16 or AMX): the loop runs int8 here and compiles no "
    "bfloat16 backbone, and compiling one takes some 50 s (the eager bfloat16 detector is tested here)",
)
def test_the_compiled_backbone_under_bfloat16_autocast_finds_what_the_eager_one_finds(tiny_run):
    weights = tiny_run.out / "best.pt"
    image = _image(tiny_run)
    # five detections for the mask head: a CPU without bfloat16 instructions emulates them, slowly
    kw = dict(score_thresh=0.05, bf16=True, max_detections=5)
    eager, compiled = Detector.from_checkpoint(weights, **kw), Detector.from_checkpoint(weights, **kw)
    said: list[str] = []
    compiled.compile(log=said.append)
    expected, got = eager.detect([image])[0], compiled.detect([image])[0]
    assert compiled.compiled and said == []
    assert expected, "the tiny model found nothing to compare"
    assert [d.label for d in got] == [d.label for d in expected]
    # px: the compiled code rounds to bfloat16 where the eager one does, not always at the same steps
    np.testing.assert_allclose([d.box for d in got], [d.box for d in expected], atol=2.0)
    assert all(type(v) is float for v in got[0].box)  # float32 detections, as the eager bf16 gives
    assert _precision_of(compiled) == "bfloat16, compiled"


def test_a_backbone_that_cannot_be_compiled_runs_eager_and_says_so_once(tiny_run):
    import torch._inductor.config as inductor_config

    weights = tiny_run.out / "best.pt"
    image = _image(tiny_run)
    detector = Detector.from_checkpoint(weights, score_thresh=0.05)
    expected = Detector.from_checkpoint(weights, score_thresh=0.05).detect([image])[0]
    said: list[str] = []
    detector.compile(log=said.append)
    # a C++ compiler that is not there, and no compiled graph from an earlier test to fall back on
    with inductor_config.patch({"cpp.cxx": ("/nonexistent/c++",), "fx_graph_cache": False}):
        first = detector.detect([image])[0]
        second = detector.detect([image])[0]
    assert len(said) == 1
    assert said[0].startswith("torch.compile of the backbone failed (InductorError: ")
    assert "/nonexistent/c++" in said[0] and said[0].endswith("; it runs uncompiled")
    assert not detector.compiled and _precision_of(detector) == "float32"
    for got in (first, second):
        assert [d.box for d in got] == [d.box for d in expected]  # the eager network, exactly
