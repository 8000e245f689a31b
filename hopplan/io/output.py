"""Writing output files whole or not at all: a file appears only once it is complete."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hopplan.errors import InputError


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: str | Path, obj: Any) -> None:
    """Write `obj` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def check_output(path: str | Path, option: str, *, folder: bool = False, inside: Iterable[str] = ()) -> Path:
    """Check, before any work, that `path` can be written: a file, or with `folder` a folder.

    A command calls this for each of its output options first, so that a path it
    cannot write is one InputError naming `option` and the path, and nothing has been
    computed or written yet. `inside` names the files a folder will receive (each must
    not be a folder). Returns `path`.
    """
    path = Path(path)
    where = f"{option} {path}"
    if path.is_dir() and not folder:
        raise InputError(f"{where}: is a folder; give a file path")
    if path.exists() and folder and not path.is_dir():
        raise InputError(f"{where}: is a file, not a folder")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{where}: {parent} is a file, not a folder")
            break
    if folder:
        for name in inside:
            if (path / name).is_dir():
                raise InputError(f"{where}: {path / name} is a folder; it must be free for the file {name}")
    base = path if folder and path.is_dir() else next((p for p in path.parents if p.exists()), Path("."))
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"{where}: cannot write in {base} (permission denied)")
    return path
