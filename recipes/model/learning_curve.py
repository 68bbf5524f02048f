"""Draw a training run's learning curve (metrics.csv of `ravencam train`) as a PNG, with OpenCV only.

    python recipes/model/learning_curve.py build/model/run/metrics.csv docs/model/learning-curve.png

Train loss (mean over each epoch's steps), validation loss and each loss term, per epoch, log scale.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import cv2
import numpy as np

SERIES = [  # column, colour (BGR), thickness
    ("loss", (40, 40, 40), 2),
    ("val_loss", (0, 0, 220), 2),
    ("loss_classifier", (200, 120, 0), 1),
    ("loss_box_reg", (0, 160, 0), 1),
    ("loss_mask", (160, 0, 160), 1),
    ("loss_objectness", (0, 140, 200), 1),
    ("loss_rpn_box_reg", (120, 120, 120), 1),
    ("loss_keypoint", (0, 200, 200), 1),
]


def main(metrics_csv: str, out_png: str) -> None:
    rows = list(csv.DictReader(Path(metrics_csv).open(encoding="utf-8")))
    if not rows:
        raise SystemExit(f"{metrics_csv}: no epochs")
    steps = np.array([float(r["step"]) for r in rows])
    # a column a run did not log (loss_keypoint of a model without the branch) is left out
    values = {
        c: np.array([float(r[c]) for r in rows]) for c, _, _ in SERIES if rows[0].get(c) not in (None, "")
    }
    finite = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in values.values()])
    lo, hi = math.log10(finite.min()) - 0.1, math.log10(min(finite.max(), 100.0)) + 0.1
    w, h, ml, mr, mt, mb = 900, 520, 70, 200, 30, 50
    img = np.full((h, w, 3), 255, np.uint8)

    def xy(step: float, v: float) -> tuple[int, int]:
        x = ml + (step - 0) / max(steps.max(), 1) * (w - ml - mr)
        y = mt + (hi - math.log10(min(max(v, 10**lo), 10**hi))) / (hi - lo) * (h - mt - mb)
        return int(x), int(y)

    for e in range(math.floor(lo), math.ceil(hi) + 1):
        for m in (1, 2, 5):
            v = m * 10.0**e
            if lo <= math.log10(v) <= hi:
                y = xy(0, v)[1]
                cv2.line(img, (ml, y), (w - mr, y), (225, 225, 225), 1)
                cv2.putText(
                    img, f"{v:g}", (8, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (90, 90, 90), 1, cv2.LINE_AA
                )
    cv2.rectangle(img, (ml, mt), (w - mr, h - mb), (0, 0, 0), 1)
    for s in steps:
        x = xy(s, 1.0)[0]
        cv2.line(img, (x, h - mb), (x, h - mb + 4), (0, 0, 0), 1)
    cv2.putText(img, "step", (w // 2 - 60, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        img,
        f"0 .. {int(steps.max())}",
        (ml, h - mb + 20),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    for k, (col, colour, thick) in enumerate(s for s in SERIES if s[0] in values):
        pts = [xy(s, v) for s, v in zip(steps, values[col]) if math.isfinite(v) and v > 0]
        for a, b in zip(pts, pts[1:]):
            cv2.line(img, a, b, colour, thick, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 3, colour, -1, cv2.LINE_AA)
        y = mt + 20 + 22 * k
        cv2.line(img, (w - mr + 12, y - 4), (w - mr + 36, y - 4), colour, max(thick, 2))
        cv2.putText(img, col, (w - mr + 42, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    if not cv2.imwrite(out_png, img):
        raise SystemExit(f"{out_png}: cannot write")
    print(f"wrote {out_png}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2])
