"""Training speed of the default model's recipe on this CPU, each option as a ratio against today's recipe
measured in the same run (issue 14).

Today's recipe (Makefile MODEL_TRAIN of the first shipped model): MobileNetV3-FPN Mask R-CNN, box head 256,
540 px short side (960 long), 128 sampled RoIs and 500 RPN proposals per image, batch 2, fp32, BatchNorm
learning, every parameter trained. Each variant changes one thing (or adds the jaw-tip keypoint branch, what
the new recipe trains); all start from the shipped model's weights and take SGD steps on the same rendered
training images (written once into a temporary dataset and decoded from JPEG, as ``ravencam train`` reads
them). Each round takes one step of every variant back to back, so a change in the machine's load (it is
shared) hits a round's steps alike; printed: images/s (median over the rounds) and the speed-up over
today's recipe, the median (and range) over the rounds of the ratio within a round.

bfloat16 is also checked for what it changes: the relative difference of the loss and the cosine of the
gradients against fp32 on one batch. The data side is timed apart: decoding a JPEG pair and rasterising
its masks (what a training step reads) against rendering the pair on the fly, and what share of a step the
data takes (the most that data-loader workers could hide, on cores the step already uses).

Run: ``python bench/train_speed.py [--rounds 4] [--threads 2]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import torch

from ravencam.perception.annotations import load_annotations
from ravencam.perception.augment import Augment
from ravencam.perception.dataset import DetectionDataset, collate
from ravencam.perception.default_model import default_model_path
from ravencam.perception.models import Preprocess, create_model
from ravencam.perception.train import _freeze_batchnorm, _model_targets
from ravencam.scene import load_scene_config
from ravencam.scene.dataset import render_pair, write_dataset
from ravencam.scene.render import Renderer
from ravencam.scene.truth import pair_truth

RECIPES = Path(__file__).resolve().parents[1] / "recipes" / "model"
TODAY = {"box_batch_size_per_image": 128, "rpn_post_nms_top_n_train": 500, "box_head_size": 256}

VARIANTS = {  # name: (model kwargs over TODAY, min_size, max_size, options)
    "today's recipe": ({}, 540, 960, {}),
    "+ tip keypoint branch": ({"tip_keypoint": True}, 540, 960, {}),
    "bf16 autocast": ({}, 540, 960, {"bf16": True}),
    "channels-last": ({}, 540, 960, {"channels_last": True}),
    "frozen BatchNorm": ({}, 540, 960, {"freeze_bn": True}),
    "64 RoIs per image": ({"box_batch_size_per_image": 64}, 540, 960, {}),
    "480 px images": ({}, 480, 854, {}),
    "new: kp+bf16+frozen BN": ({"tip_keypoint": True}, 540, 960, {"bf16": True, "freeze_bn": True}),
}


def build(kwargs: dict, min_size: int, max_size: int, options: dict):
    model = create_model(
        "mobilenet_v3_fpn",
        5,
        init=str(default_model_path()),
        preprocess=Preprocess(min_size=min_size, max_size=max_size),
        **{**TODAY, **kwargs},
    )
    if options.get("channels_last"):
        model.to(memory_format=torch.channels_last)
    params = [p for p in model.parameters() if p.requires_grad]
    return model, torch.optim.SGD(params, lr=1e-3, momentum=0.9, weight_decay=1e-4)


def step(model, optimizer, images, targets, tip_labels, options) -> float:
    model.train()
    if options.get("freeze_bn"):
        _freeze_batchnorm(model)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if options.get("bf16") else nullcontext()
    has_kp = model.roi_heads.has_keypoint()
    t0 = time.perf_counter()
    with ctx:
        losses = model(images, _model_targets(targets, images, tip_labels if has_kp else None))
        total = sum(losses.values())
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    return time.perf_counter() - t0


def bf16_check(images, targets) -> tuple[float, float]:
    """(relative loss difference, gradient cosine) of bf16 autocast against fp32 on one batch."""
    out = []
    for bf16 in (False, True):
        torch.manual_seed(0)
        model, _ = build({}, 540, 960, {})
        model.train()
        _freeze_batchnorm(model)  # the same statistics both ways
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext()
        torch.manual_seed(1)  # the same RoI sampling
        with ctx:
            total = sum(model(images, _model_targets(targets)).values())
        total.backward()
        grad = torch.cat([p.grad.reshape(-1) for p in model.parameters() if p.grad is not None])
        out.append((float(total.detach()), grad))
    (l32, g32), (l16, g16) = out
    return abs(l16 - l32) / abs(l32), float(torch.nn.functional.cosine_similarity(g32, g16, dim=0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=4, help="rounds of one timed step per variant")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    config = load_scene_config(RECIPES / "train-scenes.toml")
    with tempfile.TemporaryDirectory() as tmp:
        write_dataset(Path(tmp), 3, seed=5, config=config)
        data = load_annotations(Path(tmp))
        classes = data.classes
        tip_labels = {classes.index_of(c) for c in classes.members("grasper")}
        ds = DetectionDataset(data, augment=Augment(classes), seed=0)
        batches = [collate([ds[i], ds[i + 1]]) for i in range(0, 4, 2)]

        # data side: decode + rasterise (+ augment) one image, against rendering one pair (two images)
        t_decode = statistics.median(_timed(lambda: ds[0]) for _ in range(5))
        renderer = Renderer(config.camera)

        def render():
            scene, rp = render_pair(renderer, config, 9, 0)
            pair_truth(scene, rp)

        t_render = statistics.median(_timed(render) for _ in range(3)) / 2

        names = [n for n in args.variants.split(",") if n in VARIANTS]
        models = {n: build(*VARIANTS[n]) for n in names}
        times: dict[str, list[float]] = {n: [] for n in names}
        for n in names:  # warm-up: oneDNN picks its kernels on the first step
            step(*models[n], *batches[0], tip_labels, VARIANTS[n][3])
        ratios: dict[str, list[float]] = {n: [] for n in names}
        for r in range(args.rounds):  # one step of every variant per round: the load moves between rounds
            this = {}
            for n in names:
                images, targets = batches[r % len(batches)]
                this[n] = step(*models[n], images, targets, tip_labels, VARIANTS[n][3])
                times[n].append(this[n])
            for n in names:
                ratios[n].append(this[names[0]] / this[n])
        loss_diff, cosine = bf16_check(*batches[0])

    base = statistics.median(times[names[0]])
    print(
        f"training steps of 2 rendered 1280×720 images, {args.threads} threads, {args.rounds} rounds of one "
        "step per variant, from the shipped model's weights; speed-up: median over rounds of today's step "
        "time over the variant's in the same round"
    )
    print(f"{'variant':<24} {'s/step':>7} {'images/s':>9} {'vs today':>9} {'range':>13}")
    for n in names:
        t = statistics.median(times[n])
        r = ratios[n]
        print(f"{n:<24} {t:7.2f} {2 / t:9.2f} {statistics.median(r):8.2f}× {min(r):5.2f}–{max(r):.2f}×")
    print(
        f"bf16 against fp32 on one batch: loss differs by {100 * loss_diff:.2f} %, gradient cosine {cosine:.4f}"
    )
    print(
        f"data per image: decode JPEG + masks + augment {1000 * t_decode:.0f} ms, render on the fly "
        f"{1000 * t_render:.0f} ms ({t_render / t_decode:.1f}× the decode); the data is "
        f"{100 * 2 * t_decode / (base + 2 * t_decode):.0f} % of a step of today's recipe"
    )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
