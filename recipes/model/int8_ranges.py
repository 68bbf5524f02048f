"""Record the int8 activation ranges of a model beside it (``model.pt`` → ``model.int8.json``).

``make model-ship`` runs it for the shipped model, so that ``perception.precision = int8`` (``auto`` on a
CPU without bfloat16 instructions) needs no calibration at run time. The ranges are the min and max of
each activation over 8 images of rendered dry-lab scenes (``ravencam.perception.int8``).

    python recipes/model/int8_ranges.py [WEIGHTS]    # default: the shipped model
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ravencam.perception.default_model import default_model_path
from ravencam.perception.detector import Detector
from ravencam.perception.int8 import calibrate_ranges, calibration_images, ranges_path_beside
from ravencam.perception.weights import file_sha256


def main() -> None:
    weights = Path(sys.argv[1]) if len(sys.argv) > 1 else default_model_path()
    detector = Detector.from_checkpoint(weights, proposals=100)  # the loop's perception.proposals
    t0 = time.perf_counter()
    ranges = calibrate_ranges(detector, calibration_images(), weights_sha256=file_sha256(weights))
    path = ranges.save(ranges_path_beside(weights))
    count = sum(len(v) for v in ranges.parts.values())
    print(f"{path}: {count} ranges over {ranges.images} images in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
