"""Data-parallel training under torchrun: 2 CPU processes (gloo), 2 steps."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch
from ddp_worker import digest

from ravencam.perception.checkpoint import load_checkpoint
from ravencam.perception.models import build_model

HERE = Path(__file__).parent


def test_two_cpu_ranks_train_identical_weights_and_rank_0_writes_one_checkpoint(shapes_data, tmp_path):
    out = tmp_path / "run"
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "CUDA_VISIBLE_DEVICES": "",
        "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
    }
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        str(HERE / "ddp_worker.py"),
        str(shapes_data[0]),
        str(out),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranks = [json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [r["steps"] for r in ranks] == [2, 2] and {r["world"] for r in ranks} == {2}
    assert ranks[0]["digest"] == ranks[1]["digest"]
    assert sorted(p.name for p in out.iterdir()) == [
        "best.pt",
        "last.pt",
        "metrics.csv",
        "rank0.json",
        "rank1.json",
    ]
    ckpt = load_checkpoint(out / "last.pt")
    names = {n for n, _ in build_model("mobilenet_v3_fpn", 5).named_parameters()}
    params = {k: v for k, v in ckpt["model"].items() if k in names}
    assert ckpt["train"]["step"] == 2 and len(params) == len(names) and digest(params) == ranks[0]["digest"]
    assert len((out / "metrics.csv").read_text().strip().splitlines()) == 2  # header and rank 0's one epoch
    assert not any(k.startswith("module.") for k in ckpt["model"])  # the DDP wrapper is not saved
    assert isinstance(ckpt["model"]["roi_heads.box_predictor.cls_score.weight"], torch.Tensor)
