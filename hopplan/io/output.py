"""Writing output files whole or not at all, and one run at a time per output.

Each file is written to a temporary name unique to the run and renamed onto its
path once complete (`atomic_path`), so that concurrent runs never interleave a
file and an interrupted one never leaves half a file.

A command run (`command_outputs`, entered by the CLI around each subcommand)
also claims its outputs before any work (`check_output`): the checks of the
path, then a lock file beside it taken with O_EXCL (a second run into the same
output refuses with one line; a lock whose process is gone is taken over),
which is also a real write into the folder (a check `os.access` passes as root,
e.g. /proc). While the run lasts, files under a claimed output are left at their
temporaries; they are renamed together when the command succeeds, with Ctrl-C
held off for those few renames, and removed if it fails or is interrupted. An
output folder so holds the previous complete set of files or the new one, never
a mix. An input that is also a claimed output (`check_input`) is refused.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hopplan.errors import HopplanError, InputError, OutputError

LOCK_SUFFIX = ".lock"


@dataclass
class _Claim:
    """One output a run has claimed: a file, or a folder and the names it will receive."""

    path: Path  # resolved
    option: str
    folder: bool
    inside: frozenset[str]
    lock: Path
    existed: bool  # the folder was there before the run (else an empty one is removed on failure)

    def covers(self, path: Path) -> bool:
        """Whether writing `path` (resolved) writes this output."""
        return path == self.path or (self.folder and self.path in path.parents)

    def collides(self, path: Path) -> bool:
        """Whether `path` (resolved) is this output, one of its files, or a folder holding it."""
        return (path == self.path or (self.folder and path.parent == self.path and path.name in self.inside)
                or path in self.path.parents)


@dataclass
class Outputs:
    """The outputs of one command run: claimed before any work, committed together at its end."""

    claims: list[_Claim] = field(default_factory=list)
    pending: list[tuple[Path, Path]] = field(default_factory=list)  # (temporary, final)
    made: list[Path] = field(default_factory=list)  # folders created by claiming

    def claim(self, path: Path, option: str, folder: bool, inside: Iterable[str]) -> None:
        """Lock `path` for this run; InputError if another run holds it or this run already writes it."""
        real = path.resolve()
        where = f"{option} {path}"
        for other in self.claims:
            if real == other.path and other.folder:
                raise InputError(f"{where}: is the {other.option} folder; give a file path")
            if other.collides(real) or (folder and other.path.parent == real and other.path.name in inside):
                raise InputError(f"{where}: would be written twice, also as a file of {other.option} {other.path}; "
                                 f"give another path" if other.folder else
                                 f"{where}: would be written twice, also as {other.option}; give another path")
        parent = real.parent
        missing = [p for p in (parent, *parent.parents) if not p.exists()][::-1]
        try:
            for p in missing:
                p.mkdir()
                self.made.append(p)
            lock = _lock(parent / f".{real.name}{LOCK_SUFFIX}", where)
        except OSError as exc:
            raise InputError(f"{where}: cannot write in {parent}: {exc.strerror or exc}") from None
        self.claims.append(_Claim(real, option, folder, frozenset(inside), lock, real.exists()))

    def owner(self, path: Path) -> _Claim | None:
        """The claim that covers writing `path`, if any."""
        real = path.resolve()
        return next((c for c in self.claims if c.covers(real)), None)

    def commit(self) -> None:
        """Rename every finished temporary onto its path, with SIGINT and SIGTERM held off meanwhile."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for tmp, final in self.pending:
                try:
                    os.replace(tmp, final)
                except OSError as exc:
                    raise OutputError(f"{final}: cannot write: {exc.strerror or exc}") from None
            self.pending.clear()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def close(self) -> None:
        """Remove what the run leaves unfinished: its temporaries, its locks, and folders it made still empty."""
        for tmp, _ in self.pending:
            tmp.unlink(missing_ok=True)
        self.pending.clear()
        for c in self.claims:
            c.lock.unlink(missing_ok=True)
        for c in self.claims:
            if c.folder and not c.existed:
                _rmdir_if_empty(c.path)
        for p in reversed(self.made):
            _rmdir_if_empty(p)
        self.claims.clear()
        self.made.clear()


_active: Outputs | None = None  # the command run in progress, if any


def _lock(lock: Path, where: str) -> Path:
    """Create `lock` with O_EXCL holding this process's id; take over one whose process is gone."""
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = _holder(lock)
            if pid is not None and pid != os.getpid() and _alive(pid):
                raise InputError(f"{where}: another hopplan run (process {pid}) is writing it; wait for it to "
                                 f"finish (or remove {lock} if none is)") from None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        return lock
    raise InputError(f"{where}: cannot take the lock {lock}")


def _holder(lock: Path) -> int | None:
    try:
        return int(lock.read_text().strip())
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _rmdir_if_empty(path: Path) -> None:
    with suppress(OSError):
        path.rmdir()


@contextmanager
def command_outputs() -> Iterator[Outputs]:
    """The scope of one command run: outputs claimed in it are committed if it succeeds (or fails with
    errors.RunFailedError, whose outputs say why), else discarded."""
    global _active
    outer, _active = _active, Outputs()
    run = _active
    try:
        yield run
    except HopplanError as exc:
        if getattr(exc, "keep_outputs", False):  # a run that failed but wrote why (errors.RunFailedError)
            run.commit()
        raise
    else:
        run.commit()
    finally:
        run.close()
        _active = outer


def _temporary(path: Path) -> Path:
    """A name beside `path`, unique to this run, with the same suffix (writers pick formats by it)."""
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.part{path.suffix}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; it becomes `path` only if the block succeeds.

    Outside a command run it is renamed at once; under a claimed output, at the run's end.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create its folder: {exc.strerror or exc}") from None
    tmp = _temporary(path)
    run = _active
    deferred = False
    try:
        yield tmp
        if run is not None and run.owner(path) is not None:
            run.pending.append((tmp, path))
            deferred = True
        else:
            os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    finally:
        if not deferred:
            tmp.unlink(missing_ok=True)


def write_json(path: str | Path, obj: Any) -> None:
    """Write `obj` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def check_input(path: str | Path, what: str) -> None:
    """InputError if the input `path` is also an output of the command run (it would be overwritten)."""
    if _active is None:
        return
    real = Path(path).resolve()
    for c in _active.claims:
        if c.collides(real):
            raise InputError(f"{path}: the {what} is also the output {c.option} {c.path}; "
                             f"the run would overwrite its own input")


def check_output(path: str | Path, option: str, *, folder: bool = False, inside: Iterable[str] = ()) -> Path:
    """Check, before any work, that `path` can be written: a file, or with `folder` a folder.

    A command calls this for each of its output options first, so that a path it
    cannot write is one InputError naming `option` and the path, and nothing has been
    computed or written yet. `inside` names the files a folder will receive (each must
    not be a folder). Within a command run the output is also claimed (locked) for
    the run. Returns `path`.
    """
    path = Path(path)
    inside = tuple(inside)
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
    if _active is not None:
        _active.claim(path, option, folder, inside)
    return path
