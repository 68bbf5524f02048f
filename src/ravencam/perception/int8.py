"""Eight-bit integer inference on a CPU: the detector's RoI heads in int8.

On a CPU without bfloat16 instructions (AVX2 only) float32 is the detector's only fast format, and a
left-eye detection of the shipped model takes 0.25–0.35 s on one core: with the worker always busy that
makes the detection behind the loop's objects 0.5–0.7 s old. Static post-training quantization (torch's
FX graph mode, the ``x86`` engine: fbgemm's int8 kernels) computes the box head and the convolutions of
the mask and tip branches, most of a detection's arithmetic after the backbone, in int8 with float
scales (the mask's upsampling stays float32: :data:`INT8_PARTS`): 0.82× the time of a pair at the same
accuracy on the 16 test pairs (docs/model-card.md, Inference options).

Quantizing needs each activation's range. :func:`calibrate_ranges` records them (min and max) over a
few images; :func:`quantize_detector` builds the int8 network from them. The ranges are small (a pair
of floats per activation) and are kept in an :class:`Int8Ranges` JSON file, so that a run does not
calibrate again: the shipped model's lie in the package beside it, a model of your own is calibrated
once on rendered scenes and kept in the user's cache (:func:`ranges_for_weights`).

torch marks ``torch.ao.quantization`` deprecated (a warning on import) in favour of torchao's export
path, which needs ``torch.compile`` to be fast; where it is gone, :func:`int8_available` says so and
``perception.precision = "auto"`` stays in float32.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ravencam.errors import CheckpointError, ConfigError, OutputError
from ravencam.perception.weights import file_sha256

__all__ = [
    "INT8_PARTS",
    "Int8Ranges",
    "calibrate_ranges",
    "int8_available",
    "quantize_detector",
    "ranges_for_weights",
]

FORMAT = "ravencam-int8-ranges"
VERSION = 1

# The network's parts run in int8, as paths from the Mask R-CNN (those a model has): the RoI heads, whose
# 3 × 3 convolutions on 256 channels gain most. The backbone stays float32: in int8 it was 1.17× faster
# (its depthwise and narrow 1 × 1 convolutions are bound by memory) and its coarser features moved the
# boxes (centre RMS error 10.8 → 14.8 px on the test pairs) and the jaw tips (9.6 → 12.8 px). The RPN and
# the box and tip predictors stay float32 too: small, and their outputs are the boxes' and tips' numbers.
# So does the mask predictor (its 2 × 2 transposed convolution and the 1 × 1 to the classes): torch's
# quantized transposed convolution (x86 engine, torch 2.14) gives each RoI of a batch of two or more a
# mask that is not its own, up to 44 in logits from the one it gives that RoI alone, and not the same
# from one call to the next (found 2026-12-22: the matcher, which compares each detection's mask, lost
# objects that it found with float32 masks).
INT8_PARTS = (
    "roi_heads.box_head",
    "roi_heads.mask_head",
    "roi_heads.keypoint_head",
)

ENGINE = "x86"  # fbgemm's kernels (AVX2 and up), with oneDNN's where they are faster
CALIBRATION_IMAGES = 8  # 4 rendered pairs: 16 widened the ranges and did no better (model card)


@contextmanager
def _quiet() -> Iterator[None]:
    """torch's warnings while it builds a quantized network (the deprecation of ``torch.ao.quantization``
    and of its observers' ``reduce_range``): a run's terminal is no place for them."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", UserWarning)
        yield


def int8_available() -> bool:
    """Whether this torch quantizes for this CPU: FX graph mode present and the ``x86`` engine built."""
    try:
        with _quiet():
            import torch.ao.quantization.quantize_fx  # noqa: F401
    except ImportError:
        return False
    return ENGINE in torch.backends.quantized.supported_engines


@dataclass(frozen=True)
class Int8Ranges:
    """Each quantized part's activation ranges: ``parts[part][observer] = (lo, hi)``, plus the SHA-256
    of the weights file they were recorded for and how many images recorded them."""

    parts: dict[str, dict[str, tuple[float, float]]]
    weights_sha256: str = ""
    images: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "weights_sha256": self.weights_sha256,
            "images": self.images,
            **self.extra,
            "parts": {
                p: {k: [float(lo), float(hi)] for k, (lo, hi) in obs.items()} for p, obs in self.parts.items()
            },
        }

    def save(self, path: str | Path) -> Path:
        """Write the ranges to ``path`` (JSON; parents made, an older file replaced, a link refused).

        Raises:
            OutputError: the file cannot be written.
        """
        from ravencam.outputs import atomic_output

        with atomic_output(path, "w", what="int8 ranges", overwrite=True, parents=True) as out:
            out.write(json.dumps(self.to_json(), indent=1) + "\n")
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> Int8Ranges:
        """Read an int8 ranges file.

        Raises:
            CheckpointError: it cannot be read, is not JSON, or is not a ranges file of this version.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise CheckpointError(f"{path}: cannot read int8 ranges ({err})") from err
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise CheckpointError(f"{path}: not an int8 ranges file (its format must be {FORMAT!r})")
        if data.get("version") != VERSION:
            raise CheckpointError(
                f"{path}: int8 ranges version {data.get('version')!r}; this ravencam reads {VERSION}"
            )
        parts: dict[str, dict[str, tuple[float, float]]] = {}
        try:
            for part, obs in data["parts"].items():
                parts[part] = {}
                for name, (lo, hi) in obs.items():
                    lo, hi = float(lo), float(hi)
                    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                        raise ValueError(f"{part} {name} = [{lo}, {hi}] is no range")
                    parts[part][name] = (lo, hi)
            images = int(data.get("images", 0))
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise CheckpointError(f"{path}: its parts are not ranges of [lo, hi] pairs ({err})") from err
        extra = {
            k: v
            for k, v in data.items()
            if k not in ("format", "version", "weights_sha256", "images", "parts")
        }
        return cls(parts, str(data.get("weights_sha256", "")), images, extra)


def _qconfig_mapping() -> Any:
    from torch.ao.quantization import QConfig, get_default_qconfig_mapping
    from torch.ao.quantization.observer import (
        HistogramObserver,
        MinMaxObserver,
        default_per_channel_weight_observer,
    )

    # x86's defaults (per-channel weights, per-tensor for the transposed convolutions, fixed ranges for
    # the sigmoids) with min-max activations, whose ranges a file can hold; 7-bit activations (0–127),
    # as fbgemm needs without VNNI
    activation = MinMaxObserver.with_args(dtype=torch.quint8, quant_min=0, quant_max=127)
    mapping = get_default_qconfig_mapping(ENGINE).set_global(
        QConfig(activation=activation, weight=default_per_channel_weight_observer)
    )
    for kind, qconfig in list(mapping.object_type_qconfigs.items()):
        if qconfig is not None and isinstance(qconfig.activation(), HistogramObserver):
            mapping.set_object_type(kind, QConfig(activation=activation, weight=qconfig.weight))
    return mapping


def _parts(model: Any) -> list[str]:
    return [p for p in INT8_PARTS if _get(model, p) is not None]


def _get(model: Any, path: str) -> Any:
    obj = model
    for name in path.split("."):
        obj = getattr(obj, name, None)
    return obj


def _set(model: Any, path: str, value: Any) -> None:
    *head, last = path.split(".")
    setattr(_get(model, ".".join(head)) if head else model, last, value)


def _example(part: str, channels: int) -> tuple[Any, ...]:
    """An input of the part's shape, for FX's tracing: pooled 7 × 7 (box head) or 14 × 14 crops."""
    size = 7 if part == "roi_heads.box_head" else 14
    return (torch.zeros(2, channels, size, size),)


def _observers(module: Any) -> dict[str, Any]:
    """The observers of a prepared part whose ranges are recorded (the sigmoids' are fixed)."""
    from torch.ao.quantization.observer import HistogramObserver, MinMaxObserver

    found = {}
    for name, m in module.named_modules():
        if isinstance(m, HistogramObserver):  # a qconfig that _qconfig_mapping did not replace
            raise ConfigError(f"int8: the activation observer {name} keeps a histogram, no range")
        if isinstance(m, MinMaxObserver):
            found[name] = m
    return found


def _prepare(model: Any) -> dict[str, Any]:
    """Each part of ``model`` replaced by its FX-prepared form (observers on every activation)."""
    from torch.ao.quantization.quantize_fx import prepare_fx

    prepared = {}
    channels = model.backbone.out_channels
    with _quiet():
        mapping = _qconfig_mapping()
        for part in _parts(model):
            prepared[part] = prepare_fx(_get(model, part), mapping, _example(part, channels))
            _set(model, part, prepared[part])
    return prepared


def _convert(model: Any, prepared: dict[str, Any], floats: dict[str, Any]) -> None:
    from torch.ao.quantization.quantize_fx import convert_fx

    torch.backends.quantized.engine = ENGINE
    with _quiet():
        for part, module in prepared.items():
            _set(model, part, _RoIPart(convert_fx(module), floats[part]))


class _RoIPart(torch.nn.Module):
    """An int8 RoI head, and its float form for a frame without detections: torch's quantized kernels
    are not to be trusted with an empty batch (the transposed convolution, int8 until 2026-12-22,
    crashed the process on one; torch 2.14)."""

    def __init__(self, int8: torch.nn.Module, empty: torch.nn.Module) -> None:
        super().__init__()
        self.int8, self.empty = int8, empty

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.empty(x) if x.shape[0] == 0 else self.int8(x)


def calibrate_ranges(
    detector: Any, images_rgb: Iterable[np.ndarray], *, weights_sha256: str = ""
) -> Int8Ranges:
    """The activation ranges of ``detector``'s int8 parts over ``images_rgb`` (``(H, W, 3)`` uint8 RGB,
    detected one at a time as the loop does). ``detector``'s network is left as it was.

    Raises:
        ConfigError: no images, or int8 is not available here (:func:`int8_available`).
    """
    import copy

    _require_int8(detector)
    model = detector.model
    original = {part: _get(model, part) for part in _parts(model)}
    work = {part: copy.deepcopy(m) for part, m in original.items()}
    for part, m in work.items():
        _set(model, part, m)
    n = 0
    # every box the box head keeps reaches the mask and tip branches, whatever its score: their ranges
    # are recorded even where the model finds nothing it is sure of (a model of real images on rendered
    # scenes), and cover the activations of the boxes a scene's clutter makes too
    try:
        prepared = _prepare(model)
        with detector.keeping_every_box():
            for image in images_rgb:
                detector.detect([image])
                n += 1
        if n == 0:
            raise ConfigError("int8 calibration needs at least one image; none given")
        parts = {
            part: {name: (float(obs.min_val), float(obs.max_val)) for name, obs in _observers(module).items()}
            for part, module in prepared.items()
        }
    finally:
        for part, m in original.items():
            _set(model, part, m)
    unseen = [f"{part} {name}" for part, obs in parts.items() for name, (lo, hi) in obs.items() if lo > hi]
    if unseen:
        raise ConfigError(
            f"int8 calibration: {len(unseen)} activations saw no value in the {n} images (first: {unseen[0]}); "
            "the model proposed no box there: calibrate on images of the scenes it was trained on"
        )
    return Int8Ranges(parts, weights_sha256, n, {"engine": ENGINE})


def quantize_detector(detector: Any, ranges: Int8Ranges, *, source: str = "the int8 ranges") -> None:
    """Turn ``detector``'s network into its int8 form in place, from the activation ranges ``ranges``
    (``source`` names them in errors). The weights are quantized per output channel; the RoI heads keep
    their float form for frames without detections.

    Raises:
        ConfigError: int8 is not available here, or the detector is not on the CPU.
        CheckpointError: the ranges do not fit this network (recorded for another model or torch).
    """
    _require_int8(detector)
    model = detector.model
    parts = _parts(model)
    # ranges of a part that now stays float (recorded by an earlier ravencam) are not needed
    if not set(parts) <= set(ranges.parts):
        raise CheckpointError(
            f"{source}: ranges for the parts {sorted(ranges.parts)}, but this model's int8 parts are "
            f"{sorted(parts)}; record them again for this model"
        )
    floats = {part: _get(model, part) for part in parts}
    prepared = _prepare(model)
    try:
        for part, module in prepared.items():
            observers, recorded = _observers(module), ranges.parts[part]
            if set(observers) != set(recorded):
                missing = sorted(set(observers) - set(recorded))[:3]
                raise CheckpointError(
                    f"{source}: its {part} holds {len(recorded)} ranges but this model and torch observe "
                    f"{len(observers)} activations there (not recorded: {missing}); record them again"
                )
            for name, obs in observers.items():
                lo, hi = recorded[name]
                obs.min_val = torch.tensor(lo)
                obs.max_val = torch.tensor(hi)
    except BaseException:
        for part, m in floats.items():  # the detector stays as it was, in float
            _set(model, part, m)
        raise
    _convert(model, prepared, floats)


def _require_int8(detector: Any) -> None:
    if detector.device.type != "cpu":
        raise ConfigError(f"int8 inference runs on the CPU; this detector is on {detector.device}")
    if not int8_available():
        raise ConfigError(
            "int8 inference needs torch's FX quantization and its x86 engine, which this torch lacks; "
            "use perception.precision = float32"
        )


def ranges_path_beside(weights: str | Path) -> Path:
    """Where a model's ranges may lie beside its weights: ``model.pt`` → ``model.int8.json``."""
    weights = Path(weights)
    return weights.with_name(weights.stem + ".int8.json")


def cache_dir() -> Path:
    """ravencam's cache (``$XDG_CACHE_HOME/ravencam``, else ``~/.cache/ravencam``)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ravencam"


def calibration_images(count: int = CALIBRATION_IMAGES, seed: int = 5) -> list[np.ndarray]:
    """``count`` left and right images of rendered dry-lab scenes (the scene defaults, the training
    data's ranges; ``seed`` not one of the test scenes'), for :func:`calibrate_ranges`."""
    from ravencam.scene import SceneConfig
    from ravencam.scene.dataset import render_pair
    from ravencam.scene.render import Renderer

    config = SceneConfig()
    renderer = Renderer(config.camera)
    images: list[np.ndarray] = []
    for i in range((count + 1) // 2):
        _, pair = render_pair(renderer, config, seed, i)
        images += [pair.left.image, pair.right.image]
    return images[:count]


def ranges_for_weights(
    detector: Any, weights: str | Path, *, log: Any = None, images: Sequence[np.ndarray] | None = None
) -> tuple[Int8Ranges, Path]:
    """The int8 ranges of the model in ``weights``, and the file they came from: the file beside the
    weights (:func:`ranges_path_beside`; the shipped model has one) when it was recorded for these
    weights, else ravencam's cache, else calibrated now on ``images`` (None: :func:`calibration_images`)
    and written to the cache (a file there that does not fit is refused naming it: delete it to record
    the ranges again). ``log(message)`` is told when it calibrates, and when the cache cannot be written.

    Raises:
        CheckpointError: a ranges file found for these weights cannot be read.
    """
    sha = file_sha256(Path(weights))
    for path in (ranges_path_beside(weights), cache_dir() / "int8" / f"{sha[:16]}.json"):
        if path.is_file():
            ranges = Int8Ranges.load(path)
            if ranges.weights_sha256 == sha:
                return ranges, path
    target = cache_dir() / "int8" / f"{sha[:16]}.json"
    if log is not None:
        log(f"calibrating int8 ranges for {Path(weights).name} on rendered scenes (once; kept in {target})")
    ranges = calibrate_ranges(
        detector, images if images is not None else calibration_images(), weights_sha256=sha
    )
    try:
        ranges.save(target)
    except OutputError as err:  # a read-only home still runs, and calibrates again next time
        if log is not None:
            log(f"the int8 ranges were not kept: {err}")
    return ranges, target
