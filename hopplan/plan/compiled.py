"""IPOPT's derivative functions of a toss problem compiled to C once and kept in a user cache.

Making IPOPT's solver for a collocation problem (`TossProblem._solver`) builds the
gradient, the constraint Jacobian and the Hessian of the Lagrangian symbolically; that
is most of a `hopplan plan` process's own work (about 0.15 s of a 0.25 s plan on two
cores). Loading those functions compiled is a few milliseconds. So a solver made the
slow way is remembered, and `compile_missed` (called by `hopplan plan` once
its files are written) starts one background process per such problem that writes the
C code (CasADi's `generate_dependencies`), compiles it with the system's C compiler and
moves the library into the cache (the KEEP most recently used are kept); later solvers of the
same problem load it (`load`).

The cache key is a hash of the problem's expanded NLP as CasADi serialises it (every
constant of the problem file, the mesh, the limits and the code that built them are in
it, the symbols' names are not), the CasADi version and the platform: a change to any of
them is a new key, never a stale library. The cache folder is `$HOPPLAN_CACHE_DIR`, else
`$XDG_CACHE_HOME/hopplan`, else `~/.cache/hopplan`; `HOPPLAN_CACHE_DIR=` (empty) turns
the cache off. With no C compiler, an unwritable folder or a library that fails to
load, solvers are made as before: the cache only ever saves time.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

from hopplan.native import build_key, cache_root, compiler

SUBDIR = "solvers"
CFLAGS = ("-O0", "-fPIC", "-shared")  # -O1 takes three times as long to compile and solves no faster
STALE_LOCK_S = 900.0  # a lock older than this is from a compile that died
KEEP = 16  # libraries kept (the least recently used go first): about 4.5 MB each

_missed: dict[str, str] = {}  # key -> the serialised NLP of a solver made without the cache


def folder() -> Path | None:
    """The cache folder of compiled solvers, or None where the cache is off."""
    root = cache_root()
    return root / SUBDIR if root is not None else None


def nlp_function(nlp: dict) -> ca.Function:
    """The NLP `{"x", "p", "f", "g"}` as one expanded (SX) function, the form that is keyed and compiled."""
    return ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"]).expand()


def key(serial: str) -> str:
    """The cache key of an expanded NLP function's serialisation (`nlp_function(...).serialize()`):
    it, the CasADi version and the platform (a home folder shared by machines of two kinds), hashed."""
    digest = hashlib.sha256(f"{build_key()}\n".encode())
    digest.update(serial.encode())
    return digest.hexdigest()[:32]


def load(nlp: dict, options: dict) -> ca.Function | None:
    """IPOPT's solver of the NLP `{"x", "p", "f", "g"}` from its compiled library, or None (the cache
    is off, the NLP is not compiled yet, or its library failed to load; then the caller makes the
    solver, and the NLP is remembered for `compile_missed`)."""
    base = folder()
    if base is None:
        return None
    serial = nlp_function(nlp).serialize()
    k = key(serial)
    lib = base / f"toss-{k}.so"
    if lib.is_file():
        try:
            solver = ca.nlpsol("toss", "ipopt", str(lib), {**options, "expand": False})
            with contextlib.suppress(OSError):
                os.utime(lib)  # used now: the last to be pruned
            return solver
        except RuntimeError:
            with contextlib.suppress(OSError):
                lib.unlink()  # a broken library: compiled again after this miss
    _missed[k] = serial
    return None


def compile_missed() -> list[str]:
    """Start a background compile for each solver this process made without the cache (where a C
    compiler is found and none is compiling it already); return their keys. Never raises."""
    base, started = folder(), []
    if base is None or compiler() is None:
        return started
    for k, serial in list(_missed.items()):
        try:
            base.mkdir(parents=True, exist_ok=True)
            if (base / f"toss-{k}.so").exists() or not _lock(base / f"toss-{k}.lock"):
                continue
            source = base / f"toss-{k}.nlp"
            source.write_text(serial)
            subprocess.Popen([sys.executable, "-m", __name__, str(source)], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        except OSError:
            with contextlib.suppress(OSError):
                (base / f"toss-{k}.lock").unlink()
            continue
        del _missed[k]
        started.append(k)
    return started


def compile_nlp(source: Path) -> Path:
    """Compile the serialised NLP in `source` (`toss-KEY.nlp`) into `toss-KEY.so` beside it; the lock
    `toss-KEY.lock` and the source are removed whatever happens. Returns the library's path."""
    base, k = source.parent, source.stem.removeprefix("toss-")
    lib = base / f"toss-{k}.so"
    try:
        fn = ca.Function.deserialize(source.read_text())
        solver = ca.nlpsol("toss", "ipopt", fn, {"expand": True, "print_time": False})
        with tempfile.TemporaryDirectory(dir=base) as work:
            c_file, so_file = Path(work) / "nlp.c", Path(work) / "nlp.so"
            cwd = os.getcwd()
            os.chdir(work)  # generate_dependencies writes into the working folder
            try:
                solver.generate_dependencies(c_file.name)
            finally:
                os.chdir(cwd)
            subprocess.run([compiler() or "cc", *CFLAGS, str(c_file), "-o", str(so_file), "-lm"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            os.replace(so_file, lib)
        _prune(base)
    finally:
        for path in (source, base / f"toss-{k}.lock"):
            with contextlib.suppress(OSError):
                path.unlink()
    return lib


def compiling() -> list[Path]:
    """The compiles under way (their lock files), for a bench that must wait for them."""
    base = folder()
    return sorted(base.glob("toss-*.lock")) if base is not None and base.is_dir() else []


def wait(timeout_s: float = 300.0) -> bool:
    """Wait until no compile is under way (True), or `timeout_s` passed (False)."""
    end = time.monotonic() + timeout_s
    while any(not _stale(p) for p in compiling()):
        if time.monotonic() > end:
            return False
        time.sleep(0.2)
    return True


def _prune(base: Path, keep: int = KEEP) -> None:
    """Remove all but the `keep` most recently used libraries (an edited problem leaves its old one)."""
    libs = sorted(base.glob("toss-*.so"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in libs[keep:]:
        with contextlib.suppress(OSError):
            old.unlink()


def _stale(lock: Path) -> bool:
    try:
        return time.time() - lock.stat().st_mtime > STALE_LOCK_S
    except OSError:
        return True


def _lock(path: Path) -> bool:
    """Take the compile lock `path` (a stale one is taken over); False if another compile holds it."""
    if path.exists() and _stale(path):
        with contextlib.suppress(OSError):
            path.unlink()
    try:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


if __name__ == "__main__":  # the background compile started by compile_missed
    with contextlib.suppress(OSError):
        os.nice(10)  # the user's next commands come first
    compile_nlp(Path(sys.argv[1]))
