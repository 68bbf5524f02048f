"""Pairing many detections (issue 13, item 8): time and peak memory, dense cost matrix against the
epipolar-band candidates and sparse assignment, same run.

The baseline is the dense path forced for every size (what pairing did for any number of detections);
the new path is what ``pair_stereo`` does now. Beyond ``pairing.max_detections_per_eye`` (100 by
default, at most 10000) detections are refused before any work: the last row times that refusal.

Run: ``.venv/bin/python bench/pairing.py [--sizes 1000,3000,10000] [--no-dense-above N]``.
Peak memory is tracemalloc's (numpy's buffers included).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from ravencam.config import DEFAULT_CLASSES, PairingConfig, StereoCamera
from ravencam.errors import InputError
from ravencam.geometry import Detection, pair_stereo, pairing

LABELS = ("left_grasper", "right_grasper", "red_block", "green_block")


def crowd(n: int, seed: int = 0) -> tuple[list[Detection], list[Detection]]:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(420, 1130, n), rng.uniform(80, 640, n)
    disp, dy, w, h = (
        rng.uniform(110, 300, n),
        rng.normal(0, 2, n),
        rng.uniform(20, 60, n),
        rng.uniform(20, 60, n),
    )
    left = [
        Detection(LABELS[k % 4], 0.9, (x[k] - w[k], y[k] - h[k], x[k] + w[k], y[k] + h[k])) for k in range(n)
    ]
    xr, yr = x - disp, y + dy
    right = [
        Detection(LABELS[k % 4], 0.9, (xr[k] - w[k], yr[k] - h[k], xr[k] + w[k], yr[k] + h[k]))
        for k in range(n)
    ]
    order = rng.permutation(n)
    return left, [right[k] for k in order]


def measure(left, right, config: PairingConfig, dense: bool) -> tuple[float, float, int | str]:
    saved = pairing._DENSE_MAX
    pairing._DENSE_MAX = 10**15 if dense else saved
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        found: int | str = len(pair_stereo(left, right, StereoCamera(), DEFAULT_CLASSES, config).pairs)
    except MemoryError as err:
        found = f"MemoryError ({err})"
    except InputError as err:
        found = f"refused: {err}"
    elapsed = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    pairing._DENSE_MAX = saved
    return elapsed, peak / 2**20, found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,3000,10000")
    ap.add_argument("--no-dense-above", type=int, default=10_000, help="skip the dense baseline above N")
    args = ap.parse_args()
    print(f"{'detections/eye':>14}  {'path':<7} {'time':>9} {'peak MiB':>9}  pairs")
    for n in (int(s) for s in args.sizes.split(",")):
        left, right = crowd(n)
        config = PairingConfig(max_detections_per_eye=min(n, 10_000))
        rows = []
        if n <= args.no_dense_above:
            rows.append(("dense", *measure(left, right, config, dense=True)))
        rows.append(("new", *measure(left, right, config, dense=False)))
        for path, elapsed, peak, found in rows:
            print(f"{n:>14}  {path:<7} {elapsed:>8.2f}s {peak:>9.0f}  {found}")
        if len(rows) == 2 and isinstance(rows[0][3], int):
            print(
                f"{'':>14}  ratio   {rows[0][1] / rows[1][1]:>8.1f}× {rows[0][2] / rows[1][2]:>8.1f}×  (dense / new)"
            )
    left, right = crowd(100_000)
    elapsed, peak, found = measure(left, right, PairingConfig(), dense=False)
    print(f"{100_000:>14}  default {elapsed:>8.3f}s {peak:>9.0f}  {found}")


if __name__ == "__main__":
    main()
