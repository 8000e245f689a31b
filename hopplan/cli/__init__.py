"""The `hopplan` command line: a thin layer over the library, one module per subcommand.

Each module in this package that defines `command` is a subcommand named after
the module (`import_.py` gives `import`); its docstring's first line is the
one-line help. Modules import heavy libraries inside `command`, so `--help`
stays fast.
"""

from __future__ import annotations

import importlib
import pkgutil

import typer


def build_app() -> typer.Typer:
    app = typer.Typer(
        help="Plan and check propellantless hop (self-toss) maneuvers of free-flying robots.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        context_settings={"help_option_names": ["-h", "--help"]},
        rich_markup_mode=None,
    )

    @app.callback()
    def _root() -> None:
        """Plan and check propellantless hop (self-toss) maneuvers of free-flying robots."""
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{__name__}.{info.name}")
        fn = getattr(module, "command", None)
        if fn is not None:
            line = (fn.__doc__ or "").strip()
            app.command(name=info.name.rstrip("_"), help=line, short_help=line)(fn)  # listed whole
    return app


def main() -> None:
    build_app()()
