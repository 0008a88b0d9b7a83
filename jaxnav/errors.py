"""The errors jaxnav raises for what a user got wrong, each one line naming the flag, file or field.

    JaxnavError        every one of them; a ValueError, so `except ValueError` keeps catching them
      ArgumentError    a flag or config field out of its range: the `jaxnav` command exits 2
      FileError        a file or folder that is missing, unreadable or malformed (maps, checkpoints, encoders)
      ResumeError      a resume refused (other settings, other data, nothing to resume)

Families of their own subclass these where they are defined (`DatasetError`, `PretrainError`,
`TrackingError`, `ViewError`, ...). The command prints `jaxnav <command>: error: <message>` for any of
them, and for the OSError and ValueError the libraries underneath raise on bad input, and exits 1 (2 for
an ArgumentError); `--debug` or JAXNAV_DEBUG=1 shows the traceback instead.
"""

from __future__ import annotations

import math


class JaxnavError(ValueError):
    """A mistake in what jaxnav was given (the message says what and where)."""


class ArgumentError(JaxnavError):
    """A flag or a config field out of its range."""


class FileError(JaxnavError):
    """A file or folder that is missing, unreadable or malformed."""


class ResumeError(JaxnavError):
    """A resume refused."""


def one_line(error: BaseException) -> str:
    """The error's message on one line (an OSError's with its errno text, as Python words it)."""
    text = " ".join(str(error).split())
    return text or type(error).__name__


def exit_code(error: BaseException) -> int:
    """What the command exits with: 2 for a bad argument (argparse's own code), else 1."""
    return 2 if isinstance(error, ArgumentError) else 1


def positive_int(flag: str, value: object, low: int = 1) -> int:
    """value itself when it is an integer >= low (1 by default; not a bool), else an ArgumentError
    naming the flag."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        wanted = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ArgumentError(f"{flag} must be {wanted}, got {value!r}")
    return value


def finite_number(flag: str, value: object, low: float | None = None, high: float | None = None) -> float:
    """value itself when it is a finite number in [low, high] (either bound optional), else an ArgumentError."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and (low is None or value >= low) and (high is None or value <= high):
        return float(value)
    bounds = f" in [{low}, {high}]" if low is not None and high is not None else f" >= {low}" if low is not None else ""
    raise ArgumentError(f"{flag} must be a finite number{bounds}, got {value!r}")
