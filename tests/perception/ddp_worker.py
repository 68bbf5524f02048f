"""One rank of the torchrun test: train 2 steps, then write a digest of this rank's parameters.

Run as ``torchrun --nproc_per_node 2 ddp_worker.py TRAIN_JSON OUT``.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import torch
from perception_shapes import tiny_config

from ravencam.perception.annotations import load_annotations
from ravencam.perception.train import train


def digest(state: dict) -> str:
    h = hashlib.sha256()
    for key in sorted(state):
        h.update(key.encode())
        h.update(state[key].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def main() -> None:
    torch.set_num_threads(1)
    data, out = load_annotations(sys.argv[1]), Path(sys.argv[2])
    result = train(tiny_config(epochs=1, steps_per_epoch=2, batch_size=1), data, None, out, progress=False)
    rank = int(os.environ["RANK"])
    (out / f"rank{rank}.json").write_text(
        json.dumps(
            {
                "steps": result.steps,
                "world": int(os.environ["WORLD_SIZE"]),
                # parameters, not buffers: BatchNorm statistics of the last forward pass are each rank's own
                "digest": digest(dict(result.model.named_parameters())),
            }
        )
    )


if __name__ == "__main__":
    main()
