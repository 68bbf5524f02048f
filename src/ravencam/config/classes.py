"""The object classes, defined once: ids, display names and groups."""

from __future__ import annotations

from functools import cached_property

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["ObjectClass", "ClassList", "DEFAULT_CLASSES", "GROUPS"]

GROUPS = ("grasper", "block")


class ObjectClass(BaseModel):
    """One class of object of interest. ``id`` is the label used everywhere; background is implicit."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    name: str
    group: str


class ClassList(BaseModel):
    """The ordered class list; index ``i`` is model label ``i + 1`` (0 is background)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    classes: tuple[ObjectClass, ...] = Field(
        default=(
            ObjectClass(id="left_grasper", name="Left Grasper", group="grasper"),
            ObjectClass(id="right_grasper", name="Right Grasper", group="grasper"),
            ObjectClass(id="red_block", name="Red Block", group="block"),
            ObjectClass(id="green_block", name="Green Block", group="block"),
        ),
        min_length=1,
    )

    @model_validator(mode="after")
    def _unique(self) -> ClassList:
        ids = [c.id for c in self.classes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"class ids must be unique, got {ids}")
        return self

    # Built once (cached properties are plain attribute reads afterwards): pairing looks up every
    # detection of every frame.
    @cached_property
    def _lookup(self) -> dict[str, ObjectClass]:
        out = {c.name: c for c in self.classes}
        out.update({c.id: c for c in self.classes})
        return out

    @cached_property
    def _codes(self) -> dict[str, tuple[int, int]]:
        groups = list(dict.fromkeys(c.group for c in self.classes))
        return {k: (self.classes.index(c), groups.index(c.group)) for k, c in self._lookup.items()}

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(c.id for c in self.classes)

    def group_of(self, label: str) -> str:
        return self._by_id(label).group

    def name_of(self, label: str) -> str:
        return self._by_id(label).name

    def index_of(self, label: str) -> int:
        """Model label of a class id (1-based; 0 is background)."""
        return self.ids.index(self._by_id(label).id) + 1

    def lookup(self, label: str) -> str:
        """Class id for an id or a display name ("Left Grasper" → "left_grasper")."""
        return self._by_id(label).id

    def members(self, group: str) -> tuple[str, ...]:
        return tuple(c.id for c in self.classes if c.group == group)

    def table(self) -> dict[str, ObjectClass]:
        """Id or display name → class: one dict for hot loops (do not modify it)."""
        return self._lookup

    def codes(self) -> dict[str, tuple[int, int]]:
        """Id or display name → (class index, group index), stable integers for vectorised code."""
        return self._codes

    def _by_id(self, label: str) -> ObjectClass:
        try:
            return self._lookup[label]
        except KeyError:
            raise KeyError(f"unknown label {label!r}; known: {', '.join(self.ids)}") from None


DEFAULT_CLASSES = ClassList()
