"""One root exception; the CLI turns each into one line and its exit code.

Exit codes (documented in the README):
  1  the run itself failed (e.g. an output could not be written during the run)
  2  bad input: a problem file, recording or option the tool cannot use
  3  the target cannot be reached by any plan within the limits
  4  a plan was found but failed its verification in the simulator
  130 interrupted (Ctrl-C); the outputs are left as they were
"""

from __future__ import annotations


class HopplanError(Exception):
    """Base of every error a user can cause or meet; carries its exit code."""

    exit_code = 1


class RunFailedError(HopplanError):
    """The run completed without a usable result; its outputs, which say why, are still written (exit code 1)."""

    keep_outputs = True


class InputError(HopplanError, ValueError):
    """A file, field, row or option the tool cannot use (exit code 2)."""

    exit_code = 2


class UnreachableError(HopplanError, ValueError):
    """No plan within the limits reaches the target (exit code 3)."""

    exit_code = 3


class VerificationError(HopplanError, RuntimeError):
    """A plan missed its target when flown through the servo model (exit code 4)."""

    exit_code = 4


class OutputError(HopplanError, OSError):
    """An output that could not be written during the run (disk full, folder removed; exit code 1)."""

    exit_code = 1
