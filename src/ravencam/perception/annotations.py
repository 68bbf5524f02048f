"""Annotation files: VIA 1.x / 2.x exports, VIA 2.x project files and COCO instance JSON.

Every loader returns the same plain records (:class:`AnnotatedImage` holding :class:`Instance`), with
paths resolved against the dataset root and labels mapped to class ids of a
:class:`~ravencam.config.ClassList`. Nothing here imports torch: the records are rasterised by
:mod:`ravencam.perception.dataset`.

A bad annotation (a path that escapes the root, a missing image, an empty or malformed region, an unknown
class, a polygon of fewer than three points or lying wholly outside its image, an image of another size
than declared or larger than ``limits.max_frame_megapixels``) raises :class:`~ravencam.errors.DatasetError`
naming the file, the image and the region; with ``skip_bad=True`` the whole image is left out instead (an
image with one object unannotated would teach the model that the object is background), a warning is
issued and :attr:`Annotations.skipped` counts it. A file with no annotated object at all, or a COCO file
whose image ids repeat, is refused whatever ``skip_bad`` says.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ravencam.config import DEFAULT_CLASSES, ClassList, InputLimits, check_frame_size
from ravencam.errors import DatasetError, InputError

__all__ = [
    "ANNOTATION_FILES",
    "AnnotatedImage",
    "Annotations",
    "DatasetWarning",
    "Instance",
    "find_annotation_file",
    "load_annotations",
    "load_coco",
    "load_via",
]

ANNOTATION_FILES = ("coco.json", "via.json")
"""File names :func:`find_annotation_file` looks for in a dataset folder, in this order."""


class DatasetWarning(UserWarning):
    """A bad image was left out of a dataset because ``skip_bad`` was set."""


@dataclass(frozen=True)
class Instance:
    """One annotated object in one image, in pixels of that image (pixel edges at integers).

    Exactly one of ``polygons`` (each a flat ``[x0, y0, x1, y1, …]`` list of ≥ 3 points), ``rle`` (a COCO
    RLE dict, ``counts`` a list or a string) or ``rect`` (``(x1, y1, x2, y2)``) describes the shape.
    ``point`` is the optional reference point ``(x, y)`` px (a grasper's jaw tip).
    """

    label: str
    polygons: tuple[tuple[float, ...], ...] = ()
    rle: dict[str, Any] | None = None
    rect: tuple[float, float, float, float] | None = None
    point: tuple[float, float] | None = None
    iscrowd: bool = False


@dataclass(frozen=True)
class AnnotatedImage:
    """One image of a dataset and its objects. ``width``/``height`` are None where the file omits them."""

    path: Path
    file_name: str
    instances: tuple[Instance, ...]
    width: int | None = None
    height: int | None = None
    eye: str | None = None
    pair_id: str | None = None


@dataclass(frozen=True)
class Annotations:
    """A loaded annotation file: its images, the class list they use and what was skipped."""

    source: Path
    root: Path
    format: str
    images: tuple[AnnotatedImage, ...]
    classes: ClassList = DEFAULT_CLASSES
    skipped: tuple[str, ...] = field(default=())

    def __len__(self) -> int:
        return len(self.images)


class _Bad(Exception):
    """Internal: one bad image; turned into a DatasetError or a warning by the caller."""


def find_annotation_file(path: str | Path) -> Path:
    """The annotation file of ``path``: the file itself, or the first of ANNOTATION_FILES in a folder."""
    p = Path(path)
    if p.is_dir():
        for name in ANNOTATION_FILES:
            if (p / name).is_file():
                return p / name
        raise DatasetError(
            f"{p}: no annotation file in this folder (looked for {', '.join(ANNOTATION_FILES)})"
        )
    if not p.is_file():
        raise DatasetError(f"{p}: no such annotation file or dataset folder")
    return p


def load_annotations(
    path: str | Path,
    *,
    root: str | Path | None = None,
    classes: ClassList = DEFAULT_CLASSES,
    class_attribute: str = "class",
    skip_bad: bool = False,
    check_images: bool = True,
    limits: InputLimits = InputLimits(),
) -> Annotations:
    """Load a VIA or COCO annotation file (or a dataset folder holding one), detecting its format.

    Args:
        path: the JSON file, or a folder holding ``coco.json`` or ``via.json``.
        root: folder the image paths are relative to; default the annotation file's folder.
        classes: the class list labels are mapped onto (ids or display names, case and spaces ignored).
        class_attribute: VIA region attribute holding the class.
        skip_bad: leave bad images out with a warning instead of raising.
        check_images: check that every image file exists, and read its size from its header (checked
            against the declared size, ``limits.max_frame_megapixels`` and the regions).
        limits: the settings' ``limits`` section (the largest image accepted).
    """
    file = find_annotation_file(path)
    data = _read_json(file)
    if isinstance(data, dict) and "images" in data and "annotations" in data:
        return load_coco(
            file,
            root=root,
            classes=classes,
            skip_bad=skip_bad,
            check_images=check_images,
            data=data,
            limits=limits,
        )
    return load_via(
        file,
        root=root,
        classes=classes,
        class_attribute=class_attribute,
        skip_bad=skip_bad,
        check_images=check_images,
        data=data,
        limits=limits,
    )


def load_via(
    path: str | Path,
    *,
    root: str | Path | None = None,
    classes: ClassList = DEFAULT_CLASSES,
    class_attribute: str = "class",
    skip_bad: bool = False,
    check_images: bool = True,
    data: Any = None,
    limits: InputLimits = InputLimits(),
) -> Annotations:
    """Load a VIA 1.x export (regions a dict), a VIA 2.x export (regions a list) or a VIA 2.x project
    (``_via_img_metadata``). Shapes: ``polygon`` and ``rect``; the class is the region attribute
    ``class_attribute`` (a string, or a VIA checkbox/dropdown dict with exactly one true entry)."""
    file = Path(path)
    data = _read_json(file) if data is None else data
    base = Path(root) if root is not None else file.parent
    if not isinstance(data, dict):
        raise DatasetError(f"{file}: a VIA file is a JSON object, got {type(data).__name__}")
    if "_via_img_metadata" in data:
        fmt, entries = "via2-project", data["_via_img_metadata"]
        if not isinstance(entries, dict):
            raise DatasetError(f"{file}: _via_img_metadata must be an object, got {type(entries).__name__}")
    else:
        entries = data
        fmt = (
            "via2"
            if any(isinstance(e, dict) and isinstance(e.get("regions"), list) for e in entries.values())
            else "via1"
        )
    images: list[AnnotatedImage] = []
    skipped: list[str] = []
    for key, entry in entries.items():
        name = entry.get("filename") if isinstance(entry, dict) else None
        where = f"{file}: image {name or key!r}"
        try:
            if not isinstance(name, str) or not name:
                raise _Bad(f"{where}: entry has no 'filename'")
            image_path = _resolve(base, name, where, check_images)
            regions = entry.get("regions", [])
            if isinstance(regions, dict):  # VIA 1.x: {"0": region, "1": region}
                regions = [regions[k] for k in sorted(regions, key=_region_order)]
            if not isinstance(regions, list):
                raise _Bad(f"{where}: 'regions' must be a list or an object, got {type(regions).__name__}")
            instances = tuple(
                _via_region(r, f"{where}, region {i}", classes, class_attribute)
                for i, r in enumerate(regions)
            )
            if check_images:
                size = _checked_size(image_path, where, None, limits)
                for i, inst in enumerate(instances):
                    _inside(inst, size, f"{where}, region {i}")
            images.append(AnnotatedImage(path=image_path, file_name=name, instances=instances))
        except _Bad as bad:
            _skip_or_raise(str(bad), skip_bad, skipped)
    return _not_empty(
        Annotations(
            source=file, root=base, format=fmt, images=tuple(images), classes=classes, skipped=tuple(skipped)
        )
    )


def load_coco(
    path: str | Path,
    *,
    root: str | Path | None = None,
    classes: ClassList = DEFAULT_CLASSES,
    skip_bad: bool = False,
    check_images: bool = True,
    data: Any = None,
    limits: InputLimits = InputLimits(),
) -> Annotations:
    """Load COCO instance JSON: polygon and RLE (list or compressed ``counts``) segmentations, ``bbox``
    as a fallback shape, category names mapped onto ``classes``. A jaw tip is read from ``keypoints``
    (the first visible ``[x, y, v]``), ``point`` (as ``ravencam synth`` writes) or ``tip`` (``[x, y]``);
    ``eye`` and ``pair_id`` of an image are kept."""
    file = Path(path)
    data = _read_json(file) if data is None else data
    base = Path(root) if root is not None else file.parent
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise DatasetError(f"{file}: COCO file needs a list '{key}'")
    categories: dict[Any, str] = {}
    for c in data["categories"]:
        try:
            categories[c["id"]] = c["name"]
        except (TypeError, KeyError) as err:
            raise DatasetError(f"{file}: category {c!r} needs 'id' and 'name'") from err
    by_image: dict[Any, list[dict]] = {}
    names_of: dict[Any, list[Any]] = {}
    for im in data["images"]:
        if isinstance(im, dict):
            names_of.setdefault(im.get("id"), []).append(im.get("file_name"))
    for image_id, names in names_of.items():
        if len(names) > 1:
            shown = ", ".join(repr(n) for n in names[:3]) + (", …" if len(names) > 3 else "")
            raise DatasetError(
                f"{file}: image id {image_id!r} is used by {len(names)} images ({shown}); "
                "COCO image ids must be unique"
            )
    image_ids = set(names_of)
    for i, ann in enumerate(data["annotations"]):
        image_id = ann.get("image_id") if isinstance(ann, dict) else None
        if image_id not in image_ids:
            raise DatasetError(
                f"{file}: annotation {i} (id {_get(ann, 'id')}) refers to image_id {image_id!r}, "
                "which is not in 'images'"
            )
        by_image.setdefault(image_id, []).append(ann)
    images: list[AnnotatedImage] = []
    skipped: list[str] = []
    for im in data["images"]:
        name = _get(im, "file_name")
        where = f"{file}: image {name!r}"
        try:
            if not isinstance(name, str) or not name:
                raise _Bad(f"{file}: image {im!r} has no 'file_name'")
            width, height = _get(im, "width"), _get(im, "height")
            if not (_positive_int(width) and _positive_int(height)):
                raise _Bad(f"{where}: width and height must be positive integers, got {width!r} × {height!r}")
            image_path = _resolve(base, name, where, check_images)
            if check_images:
                _checked_size(image_path, where, (width, height), limits)
            else:
                _frame_limit(width, height, where, limits)
            instances = []
            for a in by_image.get(im["id"], []):
                at = f"{where}, annotation id {_get(a, 'id')}"
                instances.append(_coco_annotation(a, at, categories, classes, width, height))
                _inside(instances[-1], (width, height), at)
            instances = tuple(instances)
            pair = im.get("pair_id")
            images.append(
                AnnotatedImage(
                    path=image_path,
                    file_name=name,
                    instances=instances,
                    width=width,
                    height=height,
                    eye=im.get("eye"),
                    pair_id=None if pair is None else str(pair),
                )
            )
        except _Bad as bad:
            _skip_or_raise(str(bad), skip_bad, skipped)
    return _not_empty(
        Annotations(
            source=file,
            root=base,
            format="coco",
            images=tuple(images),
            classes=classes,
            skipped=tuple(skipped),
        )
    )


def _not_empty(annotations: Annotations) -> Annotations:
    """Refuse a file with no annotated object: training on it teaches nothing, scoring it says nothing."""
    if not any(image.instances for image in annotations.images):
        skipped = f", {len(annotations.skipped)} left out as bad" if annotations.skipped else ""
        raise DatasetError(
            f"{annotations.source}: no annotated object in its {len(annotations.images)} usable image(s)"
            f"{skipped}; a detector can neither learn from it nor be scored on it"
        )
    return annotations


def _frame_limit(width: int, height: int, where: str, limits: InputLimits) -> None:
    try:
        check_frame_size(width, height, limits, what=where)
    except InputError as err:
        raise _Bad(str(err)) from err


def _checked_size(
    path: Path, where: str, declared: tuple[int, int] | None, limits: InputLimits
) -> tuple[int, int]:
    """The image's size from its header (nothing is decoded), checked against ``declared`` and ``limits``."""
    from ravencam.sources.images import image_size

    size = image_size(path)
    if size is None:
        raise _Bad(f"{where}: cannot read the image {path.name} (no PNG, JPEG, TIFF, BMP or WebP header)")
    if declared is not None and size != declared:
        raise _Bad(
            f"{where}: the image is {size[0]} × {size[1]} px but the annotations say "
            f"{declared[0]} × {declared[1]}"
        )
    _frame_limit(*size, where, limits)
    return size


def _inside(inst: Instance, size: tuple[int, int], where: str) -> None:
    """Refuse a shape lying wholly outside its image: rasterised, it would vanish and its object go
    unannotated (which teaches the model that the object is background)."""
    width, height = size
    shapes = [p for p in inst.polygons] + ([inst.rect] if inst.rect is not None else [])
    for j, shape in enumerate(shapes):
        xs, ys = shape[0::2], shape[1::2]
        if max(xs) <= 0 or min(xs) >= width or max(ys) <= 0 or min(ys) >= height:
            kind = "polygon" if j < len(inst.polygons) else "box"
            number = f" {j}" if len(inst.polygons) > 1 and kind == "polygon" else ""
            raise _Bad(
                f"{where}: {kind}{number} lies wholly outside the {width} × {height} image "
                f"(x {min(xs):g} to {max(xs):g}, y {min(ys):g} to {max(ys):g})"
            )


def _via_region(region: Any, where: str, classes: ClassList, class_attribute: str) -> Instance:
    if not isinstance(region, dict):
        raise _Bad(f"{where}: a region is an object, got {type(region).__name__}")
    shape = region.get("shape_attributes")
    if not isinstance(shape, dict) or not shape:
        raise _Bad(f"{where}: empty region (no shape_attributes)")
    label = _via_label(region.get("region_attributes"), where, classes, class_attribute)
    kind = shape.get("name")
    if kind in ("polygon", "polyline"):
        xs, ys = shape.get("all_points_x"), shape.get("all_points_y")
        if not isinstance(xs, list) or not isinstance(ys, list):
            raise _Bad(f"{where}: polygon needs lists all_points_x and all_points_y")
        if len(xs) != len(ys):
            raise _Bad(f"{where}: polygon has {len(xs)} x and {len(ys)} y coordinates")
        if len(xs) < 3:
            raise _Bad(f"{where}: polygon has {len(xs)} points, needs at least 3")
        flat: list[float] = []
        for x, y in zip(xs, ys):
            flat += [_number(x, f"{where}: polygon x"), _number(y, f"{where}: polygon y")]
        return Instance(label=label, polygons=(tuple(flat),))
    if kind == "rect":
        x, y, w, h = (_number(shape.get(k), f"{where}: rect {k}") for k in ("x", "y", "width", "height"))
        if w <= 0 or h <= 0:
            raise _Bad(f"{where}: rect of size {w} × {h}, both must be > 0")
        return Instance(label=label, rect=(x, y, x + w, y + h))
    raise _Bad(f"{where}: shape {kind!r} is not supported (polygon, polyline or rect)")


def _via_label(attrs: Any, where: str, classes: ClassList, class_attribute: str) -> str:
    if not isinstance(attrs, dict) or class_attribute not in attrs:
        found = sorted(attrs) if isinstance(attrs, dict) else []
        raise _Bad(
            f"{where}: no region attribute {class_attribute!r} holding the class "
            f"(attributes: {found}; choose one with --class-attribute)"
        )
    value = attrs[class_attribute]
    if isinstance(value, dict):  # VIA checkbox: {"left_grasper": true}
        chosen = [k for k, v in value.items() if v]
        if len(chosen) != 1:
            raise _Bad(f"{where}: attribute {class_attribute!r} must select exactly one class, got {chosen}")
        value = chosen[0]
    if not isinstance(value, str) or not value.strip():
        raise _Bad(f"{where}: attribute {class_attribute!r} is empty")
    return _class_id(value, where, classes)


def _coco_annotation(
    ann: dict, where: str, categories: dict[Any, str], classes: ClassList, width: int, height: int
) -> Instance:
    cat = ann.get("category_id")
    if cat not in categories:
        raise _Bad(f"{where}: category_id {cat!r} is not in 'categories' ({sorted(categories)})")
    label = _class_id(categories[cat], where, classes)
    seg = ann.get("segmentation")
    iscrowd = bool(ann.get("iscrowd", 0))
    point = _coco_point(ann, where)
    if isinstance(seg, list) and seg:
        polygons = []
        for j, poly in enumerate(seg):
            if not isinstance(poly, list) or len(poly) % 2:
                raise _Bad(f"{where}: polygon {j} must be a flat list of x, y pairs")
            if len(poly) < 6:
                raise _Bad(f"{where}: polygon {j} has {len(poly) // 2} points, needs at least 3")
            polygons.append(tuple(_number(v, f"{where}: polygon {j}") for v in poly))
        return Instance(label=label, polygons=tuple(polygons), point=point, iscrowd=iscrowd)
    if isinstance(seg, dict):
        size, counts = seg.get("size"), seg.get("counts")
        if size != [height, width]:
            raise _Bad(
                f"{where}: RLE size {size!r} differs from the image's [height, width] [{height}, {width}]"
            )
        if isinstance(counts, list):
            if sum(counts) != width * height or any(not isinstance(c, int) or c < 0 for c in counts):
                raise _Bad(f"{where}: RLE counts must be non-negative integers summing to {width * height}")
        elif not isinstance(counts, str) or not counts:
            raise _Bad(f"{where}: RLE counts must be a list of integers or a compressed string")
        return Instance(label=label, rle={"size": list(size), "counts": counts}, point=point, iscrowd=iscrowd)
    bbox = ann.get("bbox")
    if seg in (None, [], {}) and isinstance(bbox, list) and len(bbox) == 4:
        x, y, w, h = (_number(v, f"{where}: bbox") for v in bbox)
        if w <= 0 or h <= 0:
            raise _Bad(f"{where}: bbox of size {w} × {h}, both must be > 0")
        return Instance(label=label, rect=(x, y, x + w, y + h), point=point, iscrowd=iscrowd)
    raise _Bad(f"{where}: empty or malformed segmentation (polygons, RLE, or a bbox needed)")


def _coco_point(ann: dict, where: str) -> tuple[float, float] | None:
    kp = ann.get("keypoints")
    if isinstance(kp, list) and len(kp) >= 3:
        for k in range(0, len(kp) - 2, 3):
            if kp[k + 2]:
                return (_number(kp[k], f"{where}: keypoints"), _number(kp[k + 1], f"{where}: keypoints"))
    for key in ("point", "tip"):
        value = ann.get(key)
        if value is not None:
            if not isinstance(value, list) or len(value) != 2:
                raise _Bad(f"{where}: {key} must be [x, y], got {value!r}")
            return (_number(value[0], f"{where}: {key}"), _number(value[1], f"{where}: {key}"))
    return None


def _class_id(value: str, where: str, classes: ClassList) -> str:
    for candidate in (value, value.strip(), value.strip().lower().replace(" ", "_").replace("-", "_")):
        try:
            return classes.lookup(candidate)
        except KeyError:
            continue
    known = ", ".join(f"{c.id} ({c.name})" for c in classes.classes)
    raise _Bad(f"{where}: unknown class {value!r}; known: {known}")


def _resolve(base: Path, name: str, where: str, check: bool) -> Path:
    root = base.resolve()
    path = (root / name).resolve()
    if not path.is_relative_to(root):
        raise _Bad(f"{where}: path escapes the dataset root {root}")
    if check and not path.is_file():
        raise _Bad(f"{where}: image file {path} does not exist")
    return path


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _Bad(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _get(obj: Any, key: str) -> Any:
    return obj.get(key) if isinstance(obj, dict) else None


def _region_order(key: str) -> tuple[int, str]:
    return (int(key), "") if key.isdigit() else (1 << 30, key)


def _skip_or_raise(message: str, skip_bad: bool, skipped: list[str]) -> None:
    if not skip_bad:
        raise DatasetError(message)
    warnings.warn(f"skipped: {message}", DatasetWarning, stacklevel=3)
    skipped.append(message)


def _read_json(file: Path) -> Any:
    try:
        with open(file, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise DatasetError(
            f"{file}: not valid JSON ({err.msg} at line {err.lineno}, column {err.colno})"
        ) from err
    except OSError as err:
        raise DatasetError(f"{file}: cannot read ({err.strerror})") from err
