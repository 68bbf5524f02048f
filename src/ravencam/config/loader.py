"""Settings from five layers: defaults < preset < TOML file < environment < flags (the highest wins).

The loader knows no section by name: it walks the pydantic model, so a section added to
:class:`~ravencam.config.settings.Settings` is loadable, overridable and documented at once.

- **defaults** are the model's; a **preset** (``preset = "paper"`` anywhere above) replaces some of them
  with its dotted-key values (:data:`~ravencam.config.settings.PRESETS`), so the file, env and flags still
  override what the preset chose.
- **file**: the path given, else ``$RAVENCAM_CONFIG``, else ``./ravencam.toml`` when present.
- **environment**: ``RAVENCAM_<SECTION>__<KEY>`` (``RAVENCAM_CONTROL__RING=0.4``, ``RAVENCAM_PRESET=paper``),
  case-insensitive, values parsed as TOML scalars or arrays, falling back to the raw text (string fields
  always take the raw text unless it is a quoted TOML string).
- **flags**: dotted keys (``{"control.ring": 0.4}``); string values are parsed like environment values,
  which is what ``--set KEY=VALUE`` gives.

Every error — missing file, bad TOML, unknown key, wrong type, out of range — is one
:class:`~ravencam.errors.ConfigError` naming the key, the value, what is allowed and where it came from.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
import types
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal, NamedTuple, Union, get_args, get_origin

import tomli_w
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from ravencam.config.settings import PRESETS, Settings
from ravencam.errors import ConfigError, ConfigWarning

__all__ = [
    "LoadedSettings",
    "KeyInfo",
    "ENV_PREFIX",
    "CONFIG_ENV",
    "DEFAULT_CONFIG_NAME",
    "find_config_file",
    "load_settings",
    "settings_from_options",
    "parse_assignment",
    "parse_value",
    "env_name",
    "save_settings",
    "settings_to_toml",
    "format_inline",
    "describe_field",
    "describe_keys",
    "keys_markdown",
]

ENV_PREFIX = "RAVENCAM_"
CONFIG_ENV = "RAVENCAM_CONFIG"
DEFAULT_CONFIG_NAME = "ravencam.toml"
_ENV_SEPARATOR = "__"
_SCALARS = (str, int, float, bool, list, dict)


class LoadedSettings(NamedTuple):
    """The effective settings and, for every leaf key, where its value came from.

    ``sources`` maps dotted keys to ``default``, ``preset:<name>``, ``file:<path>``,
    ``env:RAVENCAM_…`` or ``flag``. A tuple, so ``settings, sources = load_settings()`` works.
    """

    settings: Settings
    sources: dict[str, str]


class KeyInfo(NamedTuple):
    """One settable leaf key of the model, for documentation and messages."""

    key: str
    allowed: str
    default: Any
    description: str


# --- the model's shape --------------------------------------------------------------------------------


def _unwrap_optional(annotation: Any) -> Any:
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _section_model(annotation: Any) -> type[BaseModel] | None:
    """The model class when a field is a section (a nested model), else None."""
    inner = _unwrap_optional(annotation)
    if isinstance(inner, type) and issubclass(inner, BaseModel):
        return inner
    return None


def _map_value_type(annotation: Any) -> Any | None:
    """The value type when a field is a table of free keys (``dict[str, float]``), else None."""
    inner = _unwrap_optional(annotation)
    if get_origin(inner) is dict:
        args = get_args(inner)
        return args[1] if len(args) == 2 else Any
    return None


def _allowed_keys(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


def _where(source: str) -> str:
    return f"in {source[5:]}" if source.startswith("file:") else f"from {source}"


class _Leaf(NamedTuple):
    key: str  # dotted, as it appears in sources
    annotation: Any


class _Section(NamedTuple):
    key: str
    model: type[BaseModel]


def _resolve(model: type[BaseModel], dotted: str, source: str, table: bool = False) -> _Leaf | _Section:
    """Check a dotted key against the model; a leaf, or a whole section. ``table``: the value is one."""
    parts = dotted.split(".")
    current: type[BaseModel] = model
    prefix: list[str] = []
    for i, part in enumerate(parts):
        fields = current.model_fields
        if part not in fields:
            where = f"[{'.'.join(prefix)}]" if prefix else "the top level"
            what = f"section [{dotted}]" if table and i == len(parts) - 1 else f"setting {dotted!r}"
            raise ConfigError(
                f"unknown {what} {_where(source)}: {where} has no key {part!r}; "
                f"allowed keys there: {_allowed_keys(current)}"
            )
        prefix.append(part)
        annotation = fields[part].annotation
        rest = parts[i + 1 :]
        section = _section_model(annotation)
        if section is not None:
            if not rest:
                return _Section(".".join(prefix), section)
            current = section
            continue
        value_type = _map_value_type(annotation)
        if value_type is not None and len(rest) == 1:
            return _Leaf(dotted, value_type)
        if value_type is not None and not rest:
            return _Leaf(dotted, annotation)
        if rest:
            raise ConfigError(
                f"unknown setting {dotted!r} {_where(source)}: {'.'.join(prefix)!r} is a value, not a section"
            )
        return _Leaf(dotted, annotation)
    raise AssertionError("unreachable")  # pragma: no cover - the loop always returns or raises


def _flatten(
    model: type[BaseModel], prefix: str, table: Mapping[str, Any], source: str, out: dict[str, Any]
) -> None:
    """Leaf values of a (TOML) table under ``prefix``, checked against the root ``model``, into ``out``."""
    for name, value in table.items():
        dotted = f"{prefix}.{name}" if prefix else str(name)
        _put(model, dotted, value, source, out)


def _put(model: type[BaseModel], dotted: str, value: Any, source: str, out: dict[str, Any]) -> None:
    target = _resolve(model, dotted, source, table=isinstance(value, Mapping))
    if isinstance(target, _Section):
        if not isinstance(value, Mapping):
            raise ConfigError(
                f"{target.key} {_where(source)} is a section and takes a table of keys "
                f"({_allowed_keys(target.model)}), got {value!r}"
            )
        _flatten(model, target.key, value, source, out)
        return
    if _map_value_type(target.annotation) is not None and isinstance(value, Mapping):
        for entry, entry_value in value.items():  # a table of free keys merges entry by entry
            out[f"{target.key}.{entry}"] = entry_value
        return
    out[target.key] = value


def _unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    nested: dict[str, Any] = {}
    for dotted, value in flat.items():
        *parents, last = dotted.split(".")
        node = nested
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return nested


# --- values from text ---------------------------------------------------------------------------------


def _wants_text(annotation: Any) -> bool:
    inner = _unwrap_optional(annotation)
    if inner is str:
        return True
    return get_origin(inner) is Literal and all(isinstance(a, str) for a in get_args(inner))


def parse_value(text: str) -> Any:
    """A TOML scalar or array (``0.4``, ``true``, ``[1, 2]``, ``"x"``), else the text itself."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    return value if isinstance(value, _SCALARS) else text  # dates and times stay text


def _parse_for(text: str, annotation: Any) -> Any:
    if _wants_text(annotation):
        stripped = text.strip()
        if len(stripped) >= 2 and stripped[0] == stripped[-1] and stripped[0] in "\"'":
            parsed = parse_value(stripped)
            if isinstance(parsed, str):
                return parsed
        return text
    return parse_value(text)


def _put_text(model: type[BaseModel], dotted: str, text: str, source: str, out: dict[str, Any]) -> None:
    target = _resolve(model, dotted, source)
    annotation = target.annotation if isinstance(target, _Leaf) else dict
    _put(model, dotted, _parse_for(text, annotation), source, out)


def env_name(key: str) -> str:
    """The environment variable of a dotted key: ``control.ring`` → ``RAVENCAM_CONTROL__RING``."""
    return ENV_PREFIX + key.replace(".", _ENV_SEPARATOR).upper()


def parse_assignment(text: str) -> tuple[str, str]:
    """``"control.ring=0.4"`` → ``("control.ring", "0.4")``; the value is parsed later, by type."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. control.ring=0.4")
    return key, value


# --- layers -------------------------------------------------------------------------------------------


def find_config_file(
    config_file: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] = os.environ,
    cwd: str | os.PathLike[str] | None = None,
) -> Path | None:
    """The config file to read: the one given, else ``$RAVENCAM_CONFIG``, else ``./ravencam.toml`` if present.

    Raises :class:`ConfigError` when a file named explicitly (argument or env) does not exist.
    """
    if config_file is not None:
        return _existing_file(Path(config_file), "")
    named = env.get(CONFIG_ENV)
    if named:
        return _existing_file(Path(named), f" (named by {CONFIG_ENV})")
    path = Path(cwd if cwd is not None else ".") / DEFAULT_CONFIG_NAME
    return path if path.is_file() else None


def _existing_file(path: Path, named_by: str) -> Path:
    import stat

    from ravencam.outputs import os_reason, show_path

    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}{named_by}") from None
    except OSError as err:  # a name too long, a part of the path not a folder, no permission…
        raise ConfigError(f"cannot read config file {show_path(path)}{named_by}: {os_reason(err)}") from err
    if stat.S_ISDIR(mode):
        raise ConfigError(f"config file {path}{named_by} is a directory; expected a TOML file")
    return path


def _read_file(model: type[BaseModel], path: Path, out: dict[str, Any]) -> str:
    source = f"file:{path}"
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a UTF-8 text file ({err.reason} at byte {err.start})") from err
    except OSError as err:
        raise ConfigError(f"cannot read config file {path}: {err.strerror or err}") from err
    layer: dict[str, Any] = {}
    _flatten(model, "", table, source, layer)
    out.update(layer)
    return source


def _env_names(model: type[BaseModel]) -> list[str]:
    """Every environment variable the loader reads: one per leaf key and section, and ``RAVENCAM_CONFIG``."""
    names = [CONFIG_ENV]

    def walk(cls: type[BaseModel], prefix: str) -> None:
        for name, field in cls.model_fields.items():
            names.append(env_name(prefix + name))
            section = _section_model(field.annotation)
            if section is not None:
                walk(section, f"{prefix}{name}.")

    walk(model, "")
    return names


def _warn_unknown_env(model: type[BaseModel], name: str) -> None:
    rest = name.upper()[len(ENV_PREFIX) :]  # compared without the prefix every name shares
    known = {n[len(ENV_PREFIX) :]: n for n in _env_names(model)}
    close = difflib.get_close_matches(rest, list(known), n=1, cutoff=0.6)
    hint = f"; did you mean {known[close[0]]}?" if close else f"; settings are {ENV_PREFIX}<SECTION>__<KEY>"
    warnings.warn(ConfigWarning(f"{name} is not a ravencam setting and is ignored{hint}"), stacklevel=4)


def _read_env(model: type[BaseModel], env: Mapping[str, str]) -> dict[str, tuple[Any, str]]:
    """Settings in the environment; a name with no ``__`` that is not a top-level key is ignored, with a
    :class:`~ravencam.errors.ConfigWarning` naming the closest variable that is one."""
    found: dict[str, tuple[Any, str]] = {}
    for name in sorted(env):
        upper = name.upper()
        if not upper.startswith(ENV_PREFIX) or upper == CONFIG_ENV:
            continue
        rest = upper[len(ENV_PREFIX) :].lower()
        if _ENV_SEPARATOR not in rest and rest not in model.model_fields:
            _warn_unknown_env(model, name)  # a misspelt RAVENCAM_PRESET would otherwise go unnoticed
            continue
        dotted = rest.replace(_ENV_SEPARATOR, ".")
        source = f"env:{name}"
        layer: dict[str, Any] = {}
        _put_text(model, dotted, env[name], source, layer)
        for key, value in layer.items():
            found[key] = (value, source)
    return found


def _read_flags(model: type[BaseModel], flags: Mapping[str, Any]) -> dict[str, Any]:
    layer: dict[str, Any] = {}
    for dotted, value in flags.items():
        if isinstance(value, str):
            _put_text(model, dotted, value, "flag", layer)
        else:
            _put(model, dotted, value, "flag", layer)
    return layer


def load_settings(
    config_file: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] = os.environ,
    flags: Mapping[str, Any] | None = None,
    *,
    model: type[Settings] = Settings,
    presets: Mapping[str, Mapping[str, Any]] = PRESETS,
    cwd: str | os.PathLike[str] | None = None,
) -> LoadedSettings:
    """The effective settings: defaults < preset < file < env < flags, and where each value came from.

    ``config_file`` is found as :func:`find_config_file` says (``cwd`` replaces the working directory
    for the ``./ravencam.toml`` lookup). Raises :class:`ConfigError` with one message naming the key,
    the value, what is allowed and its source.
    """
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}

    def layer(items: Mapping[str, Any], source: str) -> None:
        values.update(items)
        sources.update(dict.fromkeys(items, source))

    file_values: dict[str, Any] = {}
    path = find_config_file(config_file, env, cwd)
    file_source = _read_file(model, path, file_values) if path is not None else ""
    env_values = _read_env(model, env)
    flag_values = _read_flags(model, flags or {})

    # The preset is chosen by the layers above it and fills in below them.
    preset = file_values.get("preset")
    if "preset" in env_values:
        preset = env_values["preset"][0]
    if "preset" in flag_values:
        preset = flag_values["preset"]
    if isinstance(preset, str) and preset in presets:
        preset_layer: dict[str, Any] = {}
        for dotted, value in presets[preset].items():
            _put(model, dotted, value, f"preset:{preset}", preset_layer)
        layer(preset_layer, f"preset:{preset}")
    layer(file_values, file_source)
    for key, (value, source) in env_values.items():
        layer({key: value}, source)
    layer(flag_values, "flag")

    try:
        settings = model.model_validate(_unflatten(values))
    except ValidationError as err:
        raise ConfigError(_explain(err, model, values, sources)) from err
    return LoadedSettings(settings, _effective_sources(model, settings, sources))


def settings_from_options(
    config_file: str | os.PathLike[str] | None,
    assignments: Iterable[str] = (),
    env: Mapping[str, str] = os.environ,
    *,
    cwd: str | os.PathLike[str] | None = None,
) -> LoadedSettings:
    """What a command's ``--config FILE`` and repeated ``--set KEY=VALUE`` options mean (typer-free)."""
    flags = dict(parse_assignment(a) for a in assignments)
    return load_settings(config_file, env, flags, cwd=cwd)


def _effective_sources(
    model: type[BaseModel], settings: BaseModel, sources: Mapping[str, str]
) -> dict[str, str]:
    out: dict[str, str] = {}

    def walk(cls: type[BaseModel], obj: BaseModel | None, prefix: str) -> None:
        for name, field in cls.model_fields.items():
            key = f"{prefix}{name}"
            value = getattr(obj, name, None)
            section = _section_model(field.annotation)
            if section is not None and isinstance(value, BaseModel):
                walk(section, value, key + ".")
            elif _map_value_type(field.annotation) is not None and value:
                for entry in value:
                    out[f"{key}.{entry}"] = sources.get(f"{key}.{entry}", "default")
            else:
                out[key] = sources.get(key, "default")

    walk(model, settings, "")
    return out


# --- messages -----------------------------------------------------------------------------------------


def _explain(
    err: ValidationError, model: type[BaseModel], values: Mapping[str, Any], sources: Mapping[str, str]
) -> str:
    problems = []
    for item in err.errors(include_url=False):
        loc = [str(p) for p in item["loc"]]
        message = item["msg"].removeprefix("Value error, ")
        message = message[:1].lower() + message[1:]
        # the longest prefix of the location that a layer set names the key and its source
        key = next((".".join(loc[:n]) for n in range(len(loc), 0, -1) if ".".join(loc[:n]) in sources), None)
        if key is not None:
            allowed = _allowed_at(model, key)
            detail = f"; allowed: {allowed}" if allowed else ""
            at = "" if key == ".".join(loc) else f" (at {'.'.join(loc)})"
            problems.append(f"{key} = {values[key]!r}{at} {_where(sources[key])}: {message}{detail}")
            continue
        section = ".".join(loc)
        set_here = [k for k in sources if not section or k == section or k.startswith(section + ".")]
        origin = "; set: " + ", ".join(f"{k} {_where(sources[k])}" for k in set_here) if set_here else ""
        problems.append(f"{section or 'settings'}: {message}{origin}")
    return "invalid settings: " + "; ".join(problems)


def _allowed_at(model: type[BaseModel], dotted: str) -> str:
    parts = dotted.split(".")
    cls: type[BaseModel] = model
    for i, part in enumerate(parts):
        field = cls.model_fields.get(part)
        if field is None:
            return ""
        section = _section_model(field.annotation)
        if section is not None and i < len(parts) - 1:
            cls = section
            continue
        if i == len(parts) - 2 and _map_value_type(field.annotation) is not None:
            return _type_text(_map_value_type(field.annotation))
        return describe_field(field)
    return ""


def _type_text(annotation: Any) -> str:
    annotation = _unwrap_optional(annotation)
    origin = get_origin(annotation)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(annotation))
    if origin is tuple:
        args = get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_plural(_type_text(args[0]))}"
        if args and all(a is args[0] for a in args):
            return f"array of {len(args)} {_plural(_type_text(args[0]))}"
        return "array of " + ", ".join(_type_text(a) for a in args)
    if origin in (list, set, frozenset):
        (arg,) = get_args(annotation) or (Any,)
        return f"array of {_plural(_type_text(arg))}"
    if origin is dict:
        return f"table of {_type_text(_map_value_type(annotation))}"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "table (" + ", ".join(annotation.model_fields) + ")"
    return getattr(annotation, "__name__", str(annotation))


_BOUND_WORDS = (
    ("gt", "> {}"),
    ("ge", "≥ {}"),
    ("lt", "< {}"),
    ("le", "≤ {}"),
    ("min_length", "at least {} long"),
    ("max_length", "at most {} long"),
)


def _plural(text: str) -> str:
    if text in ("int", "float", "str", "bool"):
        return text + "s"
    return text.replace("table (", "tables (", 1) if text.startswith("table (") else text


def describe_field(field: FieldInfo) -> str:
    """What a field accepts, in words: ``float > 0 and < 90``, ``one of 'axes', 'disk'``."""
    text = _type_text(field.annotation)
    # pydantic keeps constraints as annotated-types objects; read them by attribute (config imports
    # only pydantic, tomli-w and the standard library)
    bounds = []
    for meta in field.metadata:
        for attr, words in _BOUND_WORDS:
            if getattr(meta, attr, None) is not None:
                bounds.append(words.format(getattr(meta, attr)))
    if _unwrap_optional(field.annotation) is not field.annotation:
        text += " (or unset)"
    return f"{text} {' and '.join(bounds)}" if bounds else text


# --- writing ------------------------------------------------------------------------------------------


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


def settings_to_toml(settings: BaseModel) -> str:
    """Every value of ``settings`` as TOML that loads back to equal settings (unset values are left out)."""
    return tomli_w.dumps(_drop_none(settings.model_dump(mode="json")))


def save_settings(settings: BaseModel, path: str | os.PathLike[str], *, overwrite: bool = True) -> Path:
    """Write ``settings`` to ``path`` as TOML (see :func:`settings_to_toml`), atomically; returns the path.

    Raises:
        OutputError: ``path`` exists and not ``overwrite``, is a link, its folder is missing, the name is
            too long, the disk is full… (one sentence, :mod:`ravencam.outputs`).
    """
    from ravencam.outputs import atomic_output

    text = settings_to_toml(settings)
    with atomic_output(path, "w", what="config file", overwrite=overwrite) as f:
        f.write(text)
    return Path(path)


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def format_inline(value: Any) -> str:
    """One value as inline TOML: ``0.4``, ``"paper"``, ``[1.0, 2.0]``, ``{ id = "x" }``."""
    if isinstance(value, BaseModel):
        value = value.model_dump(mode="json")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_inline(v) for v in value) + "]"
    if isinstance(value, dict):
        items = [
            f"{k if _BARE_KEY.match(k) else format_inline(k)} = {format_inline(v)}"
            for k, v in value.items()
            if v is not None
        ]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    if isinstance(value, float) and math.isfinite(value) and value == int(value) and abs(value) < 1e16:
        return f"{value:.1f}"
    return tomli_w.dumps({"v": value}).removeprefix("v = ").rstrip("\n")


# --- documentation ------------------------------------------------------------------------------------


def describe_keys(model: type[BaseModel] = Settings) -> list[KeyInfo]:
    """Every leaf key of the model with what it accepts, its default and its meaning, in model order."""
    rows: list[KeyInfo] = []

    def walk(cls: type[BaseModel], prefix: str) -> None:
        for name, field in cls.model_fields.items():
            key = f"{prefix}{name}"
            section = _section_model(field.annotation)
            if section is not None:
                walk(section, key + ".")
                continue
            default = field.get_default(call_default_factory=True)
            if isinstance(default, BaseModel):
                default = default.model_dump(mode="json")
            elif isinstance(default, tuple):
                default = [d.model_dump(mode="json") if isinstance(d, BaseModel) else d for d in default]
            # a field without its own description is the whole content of its section
            description = field.description or (cls.__doc__ or "").strip().split("\n")[0]
            rows.append(KeyInfo(key, describe_field(field), default, description))

    walk(model, "")
    return rows


def keys_markdown(model: type[BaseModel] = Settings) -> str:
    """The key table of docs/config.md: key, environment variable, allowed values, default, meaning."""

    def cell(text: str) -> str:
        return text.replace("|", "\\|").replace("\n", " ")

    lines = [
        "| key | environment variable | allowed | default | meaning |",
        "| --- | --- | --- | --- | --- |",
    ]
    for info in describe_keys(model):
        default = "(unset)" if info.default is None else f"`{cell(format_inline(info.default))}`"
        if len(default) > 60:
            default = "long; see `ravencam config write`"
        lines.append(
            f"| `{info.key}` | `{env_name(info.key)}` | {cell(info.allowed)} | {default} "
            f"| {cell(info.description)} |"
        )
    return "\n".join(lines) + "\n"
