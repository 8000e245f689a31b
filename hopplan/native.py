"""CasADi functions evaluated as compiled C where a C compiler is at hand, else in CasADi's
virtual machine: the same arithmetic either way (no fast-math, no contracted multiply-adds).

A function evaluated thousands of times per call (one Runge-Kutta step, accumulated over a
toss) costs a few microseconds an evaluation in the virtual machine and an eighth of that
compiled. The library is kept on disk under a hash of its C source, so a later process (or a
fit's worker) loads it in milliseconds. Compiling takes about half a second, so a function not
yet on disk is compiled only once it has been called `NATIVE_AFTER` times (a fit's model, not
one of a mass fit's finite-difference models, each used a few times). The folder is the user
cache's `native` (`cache_root`, shared with the planner's compiled solvers: `HOPPLAN_CACHE_DIR`,
empty to turn both off); the key holds the CasADi version and the platform.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

CACHE_ENV = "HOPPLAN_CACHE_DIR"
NATIVE_AFTER = 8  # calls before a function is compiled
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off")  # IEEE arithmetic as the virtual machine's
COMPILE_TIMEOUT_S = 120.0


def cache_root() -> Path | None:
    """hopplan's cache folder: `$HOPPLAN_CACHE_DIR`, else `$XDG_CACHE_HOME/hopplan`, else
    `~/.cache/hopplan`; None where `HOPPLAN_CACHE_DIR` is set empty (the cache is off)."""
    root = os.environ.get(CACHE_ENV)
    if root is None:
        root = str(Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hopplan")
    return Path(root) if root else None


def build_key() -> str:
    """What a compiled library was built for: the CasADi version and the platform (a home folder
    may be shared by machines of two kinds)."""
    return f"casadi {ca.__version__} {sys.platform} {platform.machine()}"


def compiler() -> str | None:
    """The system's C compiler (`$CC`, else `cc`), or None."""
    return shutil.which(os.environ.get("CC", "cc"))


class Native:
    """`mapaccum(n)` of a CasADi function: the compiled library's where it is on disk, else the
    virtual machine's for the first NATIVE_AFTER calls, then the library's made then (where none
    can be made, the virtual machine's on)."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self.calls = 0
        self.compiled: ca.Function | None = None
        self._accumulated: dict[int, ca.Function] = {}

    def mapaccum(self, n: int) -> ca.Function:
        """The function applied n times in a row, each output the next input (casadi's mapaccum)."""
        self.calls += 1
        if self.compiled is None and self.calls in (1, NATIVE_AFTER + 1):
            self.compiled = compiled(self.fn, make=self.calls > 1)
            if self.compiled is not None:
                self._accumulated.clear()
        if n not in self._accumulated:
            self._accumulated[n] = (self.compiled or self.fn).mapaccum(n)
        return self._accumulated[n]


def compiled(fn: ca.Function, make: bool = True) -> ca.Function | None:
    """`fn` as compiled C loaded from the cache folder (compiled there first where it is not and
    `make`); None where that is not done (not there and not `make`, the cache off, no compiler,
    the folder not writable)."""
    root, cc = cache_root(), compiler()
    if root is None or cc is None:
        return None
    gen = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    gen.add(fn)
    source = gen.dump()
    stamp = f"{build_key()} {' '.join(FLAGS)}\n"
    digest = hashlib.sha256((stamp + source).encode()).hexdigest()[:24]
    folder = root / "native"
    lib = folder / f"{fn.name()}-{digest}.so"
    try:
        if not lib.exists():
            if not make:
                return None
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:  # compiled aside, then moved: never half a file
                src, out = Path(tmp) / "f.c", Path(tmp) / "f.so"
                src.write_text(source)
                subprocess.run([cc, *FLAGS, str(src), "-o", str(out)], check=True, capture_output=True,
                               timeout=COMPILE_TIMEOUT_S)
                os.replace(out, lib)
        return ca.external(fn.name(), str(lib))
    except (OSError, subprocess.SubprocessError, RuntimeError):
        return None
