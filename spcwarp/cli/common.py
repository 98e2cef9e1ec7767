"""Helpers every command-group module uses: the common options, option values, JSON and output paths.

The rules they implement are in ``docs/cli.md``: one option means the same in every command
(``--device``, ``--json``, ``--overwrite``, ``--unit``), a bad value is one line naming the option, and
defaults, help and valid ranges come from the settings dataclasses (numeric fields through
:func:`spcwarp.core.validate.add_option`, the others through :func:`add_choice`, :func:`add_switch` and
:func:`add_vector` here), so they are declared once.

Output paths: :func:`spcwarp.core.atomic.output_file` and :func:`spcwarp.core.atomic.output_directory`
write to hidden temporaries (``.NAME.XXXXXXXX.spcwarp-tmp.EXT``, ``.NAME.XXXXXXXX.spcwarp-partial``)
that the user never asked for; :func:`user_paths` wraps a command's output block so that an
:class:`OSError` names the user's path instead.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import math
import os
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from spcwarp.core import jsonsafe
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.validate import check_value, describe_range, field_info

DEFAULT_UNIT = "km"
"""Length unit of shape (and point) files when ``--unit`` is not given: files record none, and km is
the unit of published Gaskell ICQ models and of most small-body meshes."""


# -- command groups ------------------------------------------------------------------------------------
def add_group(sub: argparse._SubParsersAction, name: str, help: str) -> argparse._SubParsersAction:
    """Add command group ``name`` and return its sub-parsers; the group alone prints its help, exit 2."""
    p = sub.add_parser(name, help=help)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    return p.add_subparsers(dest=f"{name}_command", metavar="SUBCOMMAND")


# -- common options ------------------------------------------------------------------------------------
def _device(text: str) -> str:
    from spcwarp.core.runtime import resolve_device

    try:
        return resolve_device(text)
    except SpcwarpError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_device(
    parser: argparse.ArgumentParser, *, repeat: bool = False, help: str | None = None
) -> argparse.Action:
    """``--device``: a Warp device (``cpu``, ``cuda``, ``cuda:N``), checked when parsed.

    An unknown device is one line listing the devices that exist. The value is the resolved name
    (``cuda`` -> ``cuda:0``); absent, None (Warp's default device).

    Parameters
    ----------
    parser : argparse.ArgumentParser
    repeat : bool, keyword-only
        The option may be given several times (a list, or None when absent).
    help : str, optional, keyword-only
        What the device is used for; the default is Warp's default device.
    """
    text = help or "Warp device (cpu, cuda, cuda:N; default Warp's default device)"
    kw: dict[str, Any] = {"action": "append"} if repeat else {}
    return parser.add_argument("--device", type=_device, default=None, metavar="DEVICE", help=text, **kw)


def add_json(parser: argparse.ArgumentParser, help: str = "print JSON instead of text") -> argparse.Action:
    """``--json``: machine-readable output on standard output (print it with :func:`print_json`)."""
    return parser.add_argument("--json", action="store_true", help=help)


def print_json(obj: Any, *, indent: int = 2) -> None:
    """Print ``obj`` as strict JSON (:func:`spcwarp.core.jsonsafe.dumps`: never NaN or Infinity)."""
    print(jsonsafe.dumps(obj, indent=indent))


def add_overwrite(parser: argparse.ArgumentParser, what: str = "an existing --out file") -> argparse.Action:
    """``--overwrite``: replace ``what`` (only an earlier spcwarp output of the same kind: docs/cli.md)."""
    return parser.add_argument("--overwrite", action="store_true", help=f"replace {what}")


def add_unit(
    parser: argparse.ArgumentParser,
    what: str = "the file",
    flag: str = "--unit",
    default: str | None = DEFAULT_UNIT,
) -> argparse.Action:
    """``--unit km|m``: the length unit of ``what`` (shape files record none; default :data:`DEFAULT_UNIT`)."""
    from spcwarp.core.shapemodel import UNITS

    shown = f"default {default}" if default is not None else "default --unit"
    return parser.add_argument(
        flag, choices=sorted(UNITS), default=default, help=f"length unit of {what} ({shown})"
    )


def check_positive(value: float | None, name: str, unit: str = "") -> None:
    """Raise :class:`SpcwarpError` naming option ``name`` unless ``value`` (None: not given) is finite and > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        of = f" of {unit}" if unit else ""
        raise SpcwarpError(f"{name} must be a positive number{of}, got {value}")


# -- option values from settings dataclasses -----------------------------------------------------------
def _help(text: str, default: Any) -> str:
    return f"{text} (default {default})" if default is not None else text


def add_choice(
    parser: argparse.ArgumentParser,
    cls: type,
    name: str,
    choices: Sequence[str],
    flag: str | None = None,
    *,
    help: str = "",
    **kw: Any,
) -> argparse.Action:
    """Add the option for string field ``name`` of dataclass ``cls``: one of ``choices``, default the field's."""
    default, _ = field_info(cls, name)
    flag = flag or "--" + name.replace("_", "-")
    text = _help(help or "one of " + ", ".join(choices), default)
    return parser.add_argument(flag, choices=list(choices), default=default, help=text, dest=name, **kw)


def add_switch(
    parser: argparse.ArgumentParser, cls: type, name: str, flag: str, *, help: str
) -> argparse.Action:
    """Add the flag for bool field ``name`` of dataclass ``cls``: it sets the field to the opposite of its
    default (``--no-noise`` for ``noise=True``); the parsed value is the field's (``args.noise``)."""
    default, _ = field_info(cls, name)
    action = "store_false" if default else "store_true"
    return parser.add_argument(flag, dest=name, action=action, default=bool(default), help=help)


def signature_default(func: Callable, name: str) -> Any:
    """The default of parameter ``name`` of ``func`` (for options that set a function's keyword)."""
    return inspect.signature(func).parameters[name].default


# -- vectors: X,Y,Z and friends ------------------------------------------------------------------------
def _count(n: int | tuple[int, int] | None) -> str:
    if n is None:
        return "one or more"
    if isinstance(n, tuple):
        return f"{n[0]} or {n[1]}" if n[1] == n[0] + 1 else f"{n[0]} to {n[1]}"
    return str(n)


def parse_vector(
    text: str,
    n: int | tuple[int, int] | None = 3,
    *,
    name: str,
    what: str = "X,Y,Z",
    separators: str = ",",
    integer: bool = False,
    nonzero: bool = False,
    pad: int | None = None,
) -> tuple:
    """Numbers separated by commas (``"X,Y,Z"``) -> tuple; :class:`SpcwarpError` naming ``name`` if bad.

    Parameters
    ----------
    text : str
    n : int, (min, max) or None
        How many numbers: exactly ``n``, between ``min`` and ``max``, or (None) at least one.
    name : str, keyword-only
        The option, for messages.
    what : str, keyword-only
        How the value is written, for messages (``X,Y,Z``, ``MIN[,MAX]``, ``WxH``).
    separators : str, keyword-only
        Characters that separate the numbers (each one does; spaces are ignored).
    integer : bool, keyword-only
        Every number must be an integer (``1e3`` is one); returns ints.
    nonzero : bool, keyword-only
        Not all numbers may be zero (a direction).
    pad : int, optional, keyword-only
        Repeat the last number up to this count (``MIN[,MAX]``: one number is ``MIN,MIN``).

    Returns
    -------
    tuple of float (int with ``integer``), all finite

    Examples
    --------
    >>> parse_vector("1, 2,3", name="--center")
    (1.0, 2.0, 3.0)
    >>> parse_vector("640x480", 2, name="--image-size", what="WxH", separators=",x", integer=True)
    (640, 480)
    >>> parse_vector("10", (1, 2), name="--range", what="MIN[,MAX]", pad=2)
    (10.0, 10.0)
    >>> parse_vector("1,2", name="--center")
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --center: expected 3 finite numbers X,Y,Z, got '1,2'
    """
    kind = "integers" if integer else "numbers"
    bad = f"{name}: expected {_count(n)} {'finite ' if not integer else ''}{kind} {what}, got {text!r}"
    parts = re.split("[" + re.escape(separators) + "]", str(text).replace(" ", ""))
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        raise SpcwarpError(bad) from None
    lo, hi = (1, 1 << 30) if n is None else n if isinstance(n, tuple) else (n, n)
    if not lo <= len(vals) <= hi or not all(math.isfinite(v) for v in vals):
        raise SpcwarpError(bad)
    if integer:
        if any(v != int(v) for v in vals):
            raise SpcwarpError(bad)
        vals = [int(v) for v in vals]
    if nonzero and not any(vals):
        raise SpcwarpError(f"{name}: expected {what} not all zero, got {text!r}")
    if pad is not None:
        vals += vals[-1:] * (pad - len(vals))
    return tuple(vals)


def vector(
    n: int | tuple[int, int] | None = 3, *, name: str, bounds: dict | None = None, **kw: Any
) -> Callable:
    """An argparse ``type`` parsing with :func:`parse_vector` (keywords as there); ``bounds`` (a field's
    :func:`~spcwarp.core.validate.bounded` metadata) range-checks every number. Errors are one line."""

    def parse(text: str) -> tuple:
        try:
            v = parse_vector(text, n, name=name, **kw)
            if bounds:
                check_value(v, bounds, name)
        except SpcwarpError as exc:
            raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[1]) from None
        return v

    return parse


def format_vector(values: Sequence[float] | None, sep: str = ",") -> str | None:
    """``(30.0, 70.0)`` -> ``"30,70"`` (for help texts)."""
    return None if values is None else sep.join(f"{v:g}" for v in values)


def add_vector(
    parser: argparse.ArgumentParser,
    cls: type,
    name: str,
    flag: str | None = None,
    n: int | tuple[int, int] | None = 3,
    *,
    what: str = "X,Y,Z",
    help: str | None = None,
    separators: str = ",",
    **kw: Any,
) -> argparse.Action:
    """Add the option for tuple field ``name`` of dataclass ``cls``: default, help and range from the field
    (as :func:`spcwarp.core.validate.add_option` does for numbers), values parsed by :func:`parse_vector`.

    Parameters
    ----------
    parser, cls, name, flag : as :func:`spcwarp.core.validate.add_option`
    n, what, separators : as :func:`parse_vector`; ``integer`` comes from the field
    help : str, optional, keyword-only
        Overrides the field's doc.
    **kw : further :func:`parse_vector` keywords (``pad``)
    """
    default, meta = field_info(cls, name)
    flag = flag or "--" + name.replace("_", "-")
    parse = vector(
        n, name=flag, bounds=meta, what=what, separators=separators, integer=bool(meta.get("integer")), **kw
    )
    text = help if help is not None else meta.get("doc") or what
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if meta:
        text += f"; valid {describe_range(meta)}{unit} each"
    if default is not None:
        text += f" (default {format_vector(default, separators[-1])})"
    return parser.add_argument(flag, type=parse, default=default, metavar=what, help=text, dest=name)


# -- output paths --------------------------------------------------------------------------------------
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


__all__ = [
    "DEFAULT_UNIT",
    "add_choice",
    "add_device",
    "add_group",
    "add_json",
    "add_overwrite",
    "add_switch",
    "add_unit",
    "add_vector",
    "check_positive",
    "format_vector",
    "parse_vector",
    "print_json",
    "signature_default",
    "user_path",
    "user_paths",
    "vector",
]
