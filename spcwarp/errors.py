"""The error type for bad user input: the CLI prints its message on one line and exits non-zero."""

from __future__ import annotations


class SpcwarpError(Exception):
    """Bad input or an impossible request; the message names the file, line or field at fault."""


class InputFileError(SpcwarpError, ValueError):
    """A file that cannot be read as what it claims to be.

    Parameters
    ----------
    path : str, the file
    message : str, what is wrong
    line : int or None, 1-based line number where the problem was found
    """

    def __init__(self, path: str, message: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
