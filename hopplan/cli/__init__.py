"""The `hopplan` command line: a thin layer over the library, one module per subcommand.

Each module in this package that defines `command` is a subcommand named after
the module (`import_.py` gives `import`); its docstring's first line is the
one-line help. Modules import heavy libraries inside `command`, so `--help`
and `--version` stay fast (bench/bench_cli.py times them).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pkgutil
import sys
from typing import Annotated

import typer
from typer.core import TyperCommand

from hopplan import __version__
from hopplan.cli import common

PROG = "hopplan"


class PlainUsage(TyperCommand):
    """A subcommand whose usage line reads plainly, `hopplan simulate [OPTIONS] PROBLEM`.

    Typer writes a required argument as `{problem}`, which reads like shell syntax.
    """

    def collect_usage_pieces(self, ctx: typer.Context) -> list[str]:
        """[OPTIONS], then each argument in capitals: bracketed if optional, `...` if repeated."""
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if param.param_type_name != "argument":
                continue
            name = (param.metavar or param.name or "").upper()
            name = name if param.required else f"[{name}]"
            pieces.append(name + ("..." if param.nargs != 1 else ""))
        return pieces


def _version(show: bool) -> None:
    if show:
        print(f"{PROG} {__version__}")
        raise typer.Exit()


def build_app() -> typer.Typer:
    """The `hopplan` application with every subcommand of this package registered."""
    app = typer.Typer(
        help="Plan and check propellantless hop (self-toss) maneuvers of free-flying robots.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        context_settings={"help_option_names": ["-h", "--help"]},
        rich_markup_mode=None,
    )

    @app.callback()
    def _root(
        version: Annotated[bool, typer.Option(
            "--version", help="Show the version and exit.", is_eager=True, callback=_version)] = False,
    ) -> None:
        """Plan and check propellantless hop (self-toss) maneuvers of free-flying robots."""

    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{__name__}.{info.name}")
        fn = getattr(module, "command", None)
        if fn is not None:
            line = (fn.__doc__ or "").strip()
            app.command(name=info.name.rstrip("_"), help=line, short_help=line, cls=PlainUsage)(fn)  # listed whole
    return app


def main() -> None:
    """The `hopplan` console script (and `python -m hopplan`).

    A subcommand that marked its run finished (`common.finished`: its files written and closed, its
    helper processes reaped) ends the process at once, without Python's teardown of the libraries it
    loaded (CasADi, Pinocchio, pydantic, numpy: about 0.05 s of a `plan` or `simulate` process)."""
    try:
        build_app()(prog_name=PROG)
    except SystemExit as done:
        code = 0 if done.code is None else done.code
        if common.finished() and isinstance(code, int):
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(OSError, ValueError):  # a closed pipe: its reader left
                    stream.flush()
            os._exit(code)
        raise
