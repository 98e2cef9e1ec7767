"""Error types: bad user input (one line, exit 2) as opposed to bugs (exit 1).

Every error that spcwarp raises on purpose for bad input is a :class:`SpcwarpError`; it subclasses
:class:`ValueError`, so library callers that catch ``ValueError`` keep working. The CLI prints such an
error as one line ``spcwarp: error: MESSAGE`` and exits with status 2; anything else is a bug (exit 1).
See ``docs/cli.md`` for the rules.
"""

from __future__ import annotations


class SpcwarpError(ValueError):
    """Bad input or an impossible request; the message names the file, line, option or field at fault."""


class InputFileError(SpcwarpError):
    """A file that cannot be read as what it claims to be.

    Parameters
    ----------
    path : str
        The file.
    message : str
        What is wrong.
    line : int or None
        1-based line number where the problem was found.
    """

    def __init__(self, path: str, message: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line


class FieldError(SpcwarpError, KeyError):
    """A required field (of a sidecar, a scene, a settings mapping) is missing or unknown."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class OutputError(SpcwarpError):
    """An output path that spcwarp refuses to write (exists, holds an input, is a link, is locked...)."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: raised in the main thread so that every clean-up handler runs.

    Parameters
    ----------
    signum : int
        The signal number.
    """

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signal.Signals(signum).name)
        self.signum = signum
