"""``ravencam config show | write | keys | camera``: the effective configuration and where it came from."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ravencam.cli.app import app, fail

__all__ = ["config_app", "CONFIG_OPTION_HELP", "SET_OPTION_HELP"]

CONFIG_OPTION_HELP = "TOML config file (default: $RAVENCAM_CONFIG, else ./ravencam.toml if present)."
SET_OPTION_HELP = "Override one setting, KEY=VALUE with a dotted key (control.ring=0.4); repeatable."

config_app = typer.Typer(
    name="config",
    help="Show, write and list the configuration (flags > env > file > preset > defaults).",
    no_args_is_help=True,
)
app.add_typer(config_app, name="config")


@config_app.command("show")
def show(
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print settings and sources as one JSON object."),
) -> None:
    """Print the effective configuration, each value with where it came from (valid TOML)."""
    from ravencam.config.loader import find_config_file, format_inline, settings_from_options

    settings, sources = settings_from_options(config, set_ or ())
    if as_json:
        path = find_config_file(config)
        payload = {
            "config_file": str(path) if path is not None else None,
            "settings": settings.model_dump(mode="json"),
            "sources": sources,
        }
        typer.echo(json.dumps(payload, indent=2, ensure_ascii=False))
        return
    flat = _flat_values(settings.model_dump(mode="json"), sources)
    # TOML has no null: an unset value is shown as a comment, which loads back as unset
    lines = [
        f"{key} = {format_inline(value)}" if value is not None else f"# {key} (unset)"
        for key, value in flat.items()
    ]
    width = min(max(len(line) for line in lines), 48)  # a long value does not push every comment away
    for line, source in zip(lines, sources.values(), strict=True):
        typer.echo(f"{line.ljust(width)}  # {source}")


@config_app.command("write")
def write(
    file: Path = typer.Argument(..., help="TOML file to write.", dir_okay=False),
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
    defaults: bool = typer.Option(
        False, "--defaults", help="Write the built-in defaults, ignoring file, environment and --set."
    ),
    force: bool = typer.Option(False, "--overwrite", "--force", "-f", help="Overwrite FILE if it exists."),
) -> None:
    """Write the effective configuration (or the defaults) as TOML that loads back to the same settings."""
    from ravencam.config.loader import save_settings, settings_from_options
    from ravencam.config.settings import Settings
    from ravencam.outputs import output_path

    output_path(file, what="config file", overwrite=force)  # refused before any work; checked on writing
    if defaults:
        if config is not None or set_:
            fail("--defaults writes the built-in defaults; it takes no --config or --set")
        settings = Settings()
    else:
        settings = settings_from_options(config, set_ or ()).settings
    save_settings(settings, file, overwrite=force)
    typer.echo(f"wrote {file}")


@config_app.command("keys")
def keys(
    markdown: bool = typer.Option(False, "--markdown", help="Print the Markdown table of docs/config.md."),
) -> None:
    """List every settable key with its environment variable, allowed values, default and meaning."""
    from ravencam.config.loader import describe_keys, env_name, format_inline, keys_markdown

    if markdown:
        typer.echo(keys_markdown(), nl=False)
        return
    for info in describe_keys():
        default = "(unset)" if info.default is None else format_inline(info.default)
        typer.echo(f"{info.key}  [{info.allowed}]  default {default}  ({env_name(info.key)})")
        if info.description:
            typer.echo(f"    {info.description}")


@config_app.command("camera")
def camera(
    calibration: Path = typer.Argument(..., help="ZED factory calibration, SN<serial>.conf."),
    resolution: str = typer.Option("HD", "--resolution", "-r", help="2K, FHD, FHD1200, HD, SVGA or VGA."),
    alpha: float = typer.Option(
        0.0, "--alpha", help="0: only valid pixels (default); 1: keep every raw pixel."
    ),
) -> None:
    """Print the rectified camera of a ZED calibration: the camera table for ravencam.toml."""
    import tomli_w

    from ravencam.config.zed import load_zed_conf
    from ravencam.sources.rectify import Rectifier

    rectified = Rectifier(load_zed_conf(calibration, resolution), alpha=alpha).camera
    typer.echo(f"# rectified from {calibration} ({resolution}, alpha {alpha})")
    typer.echo(tomli_w.dumps({"camera": rectified.model_dump(mode="json")}), nl=False)


def _flat_values(nested: dict, sources: dict[str, str]) -> dict[str, object]:
    """The value of each dotted key of ``sources`` in the dumped settings, in the same order."""
    out: dict[str, object] = {}
    for key in sources:
        node: object = nested
        for part in key.split("."):
            node = node[part]  # type: ignore[index]
        out[key] = node
    return out
