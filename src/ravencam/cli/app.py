"""The typer application, the shared error handling and the ``--version`` flag."""

from __future__ import annotations

import warnings
from typing import NoReturn

import typer
from typer.core import TyperGroup

from ravencam.errors import RavencamError, RavencamWarning

__all__ = ["app", "main", "fail", "EXIT_USAGE"]

EXIT_USAGE = 2


class _Group(TyperGroup):
    """Turns any RavencamError raised by a command into one line on stderr and exit code 2, and each
    RavencamWarning into one ``warning: …`` line."""

    def invoke(self, ctx):  # ctx: click.Context (typer vendors click in newer releases)
        with warnings.catch_warnings():
            warnings.simplefilter("default", RavencamWarning)
            shown = warnings.showwarning

            def show(message, category, filename, lineno, file=None, line=None):
                if issubclass(category, RavencamWarning):
                    typer.echo(f"warning: {message}", err=True)
                else:
                    shown(message, category, filename, lineno, file, line)

            warnings.showwarning = show
            try:
                return super().invoke(ctx)
            except RavencamError as err:
                typer.echo(f"error: {err}", err=True)
                raise typer.Exit(EXIT_USAGE) from err
            except ImportError as err:  # torch & co. installed --no-deps, or broken: say what to install
                from ravencam.dependencies import missing_dependency

                message = missing_dependency(err)
                if message is None:
                    raise
                typer.echo(f"error: {message}", err=True)
                raise typer.Exit(EXIT_USAGE) from err


app = typer.Typer(
    cls=_Group,
    name="ravencam",
    help="Autonomous stereo endoscope camera control for surgical robots (RAVEN II / IBIS arm).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from ravencam import __version__

        typer.echo(f"ravencam {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool | None = typer.Option(
        None, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Autonomous stereo endoscope camera control for surgical robots (RAVEN II / IBIS arm)."""


def fail(message: str, code: int = EXIT_USAGE) -> NoReturn:
    """Print one line to stderr and exit with ``code`` (2: the user's input or environment)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def main() -> None:
    """Console entry point."""
    app(prog_name="ravencam")
