"""What every subcommand shares: error handling, option types, output folders."""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Annotated, Any

import typer

from hopplan.errors import HopplanError
from hopplan.io.output import check_output, command_outputs

ProblemArg = Annotated[Path, typer.Argument(help="Problem file (TOML), e.g. problems/nps_fss_s3.toml.")]
OutOpt = Annotated[Path | None, typer.Option("--out", help="Output folder (default: out/<command>).")]
AnimateOpt = Annotated[bool, typer.Option("--animate", help="Also write an animation of the hop (GIF).")]


_finished = False  # set by `finish`: the console script may end this process without Python's teardown


def finish() -> None:
    """Mark this command's run finished: every file written and closed, every helper process reaped or
    detached, stdout the last thing left (flushed by cli.main); the console script then exits at once."""
    global _finished
    _finished = True


def finished() -> bool:
    """Whether the command run in this process marked itself finished (`finish`)."""
    return _finished


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print one error line to stderr; return the Exit to raise."""
    print(f"hopplan: error: {message}", file=sys.stderr)
    return typer.Exit(code)


def user_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Run a subcommand as one command run (io.output: outputs claimed, then written together or not at
    all); a HopplanError is one line on stderr and its exit code, Ctrl-C one line and 130 (never a traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            with command_outputs():
                return fn(*args, **kwargs)
        except HopplanError as exc:
            raise fail(str(exc), exc.exit_code) from None
        except KeyboardInterrupt:
            raise fail("interrupted; the outputs were left as they were", 130) from None

    return wrapper


def out_folder(out: Path | None, command: str, inside: Iterable[str] = ()) -> Path:
    """The --out folder (default out/<command>), checked before any work: an InputError if it cannot be
    written, or if one of the files it will receive (`inside`) is a folder. Not created here (out_dir)."""
    path = out if out is not None else Path("out") / command
    return check_output(path, "--out", folder=True, inside=inside)


def out_dir(folder: Path) -> Path:
    """Create the output folder once the work is done and its files are about to be written."""
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def deg_opt(value: float | None) -> float | None:
    """Degrees from the command line to radians inside."""
    return None if value is None else math.radians(value)
