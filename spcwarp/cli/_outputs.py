"""Helpers of the command modules for outputs: errors name the user's output path, never a temporary.

:func:`spcwarp.core.atomic.output_file` and :func:`spcwarp.core.atomic.output_directory` write to hidden
temporaries (``.NAME.XXXXXXXX.spcwarp-tmp.EXT``, ``.NAME.XXXXXXXX.spcwarp-partial``) that the user
never asked for; an :class:`OSError` raised while writing or renaming one would otherwise print that
name. :func:`user_paths` wraps a command's output block and rewrites such errors.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from pathlib import Path

_TEMP = re.compile(r"^\.(?P<name>.+)\.[0-9a-f]{8}(?:\.spcwarp-tmp(?:\..*)?|\.spcwarp-partial)$")


def user_path(name: str | os.PathLike | None, out: str | os.PathLike) -> str | None:
    """``name`` with its first temporary component (and everything below it) stated as under ``out``.

    Parameters
    ----------
    name : path from an OSError (or None)
    out : the output path as the user gave it

    Examples
    --------
    >>> user_path("/d/.m.npz.0a1b2c3d.spcwarp-tmp.npz", "m.npz")
    'm.npz'
    >>> user_path("/d/.fig.0a1b2c3d.spcwarp-partial/.a.png.00ff00ff.spcwarp-tmp.png", "fig")
    'fig/a.png'
    >>> user_path("/etc/passwd", "x")
    '/etc/passwd'
    """
    if name is None:
        return None
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    parts = Path(os.fspath(name)).parts
    for i, part in enumerate(parts):
        if _TEMP.match(part):
            rest = []
            for q in parts[i + 1 :]:
                m = _TEMP.match(q)
                rest.append(m.group("name") if m else q)
            return os.path.join(os.fspath(out), *rest)
    return os.fspath(name)


@contextlib.contextmanager
def user_paths(out: str | os.PathLike | None) -> Iterator[None]:
    """Re-raise an :class:`OSError` whose file names are temporaries of ``out`` with the user's path.

    ``out`` None (no output asked for): errors pass unchanged.
    """
    try:
        yield
    except OSError as exc:
        if out is None:
            raise
        first, second = user_path(exc.filename, out), user_path(exc.filename2, out)
        if (first, second) == (exc.filename, exc.filename2) or exc.errno is None:
            raise
        if second == first:
            second = None
        new = OSError(exc.errno, exc.strerror or str(exc), first, None, second)
        raise new from None
