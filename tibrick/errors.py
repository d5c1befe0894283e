"""Exceptions shared by every part of tibrick, and the exit statuses they map to.

* :class:`InputError`: bad input (scene file, option, value): exit status 2.
* :class:`NumericalError`: the simulation became unstable or non-finite: exit 3.
* :class:`Interrupted`: a run stopped by SIGINT (exit 130) or SIGTERM (exit 143) after
  writing a checkpoint; ``tibrick run --resume RUN_DIR`` goes on.

Their ``str()`` is a single line, fit to print as the only line on stderr.
"""
from __future__ import annotations


class TibrickError(Exception):
    """Base of every error tibrick raises on purpose."""

    exit_status = 1


class InputError(TibrickError):
    """Bad input: a scene file, a command-line option or a value (exit 2)."""

    exit_status = 2


class NumericalError(TibrickError):
    """A numerical failure: instability or non-finite values (exit 3)."""

    exit_status = 3


class Interrupted(TibrickError):
    """A run stopped on SIGINT / SIGTERM at a chunk boundary, its checkpoint written:
    exit 130 (SIGINT) or 143 (SIGTERM)."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = int(signum)
        self.exit_status = 143 if self.signum == 15 else 130


class PlausibilityWarning(UserWarning):
    """An input that is allowed but unlikely to be meant (a brick 60 m long, a wave
    speed of 1e6 m/s, a probe far from any body): one line naming the key; the
    command goes on.  The command line prints it on stderr as
    ``tibrick: warning: <line>``."""
