"""Valid ranges of numeric settings, declared once on the settings dataclasses and checked once.

A settings field declares its range with :func:`bounded`; the dataclass calls :func:`check_bounds` in
``__post_init__``; the CLI builds its options from the same fields with :func:`add_option`, so the
default, the help text and the range a user sees are the ones the library enforces. Upper bounds keep
memory within a workstation (documented per field).

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class S:
...     n: int = bounded(4, lo=1, hi=16, integer=True, doc="rays per pixel side", option="--samples")
...     def __post_init__(self):
...         check_bounds(self)
>>> S(n=8).n
8
>>> S(n=100)
Traceback (most recent call last):
...
spcwarp.core.errors.SpcwarpError: --samples: must be an integer in [1, 16], got 100
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

from spcwarp.core.errors import SpcwarpError


def bounded(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
    doc: str = "",
    option: str | None = None,
    unit: str = "",
) -> Any:
    """A dataclass field with a documented valid range ``[lo, hi]`` (open ends with ``lo_open``/``hi_open``).

    Parameters
    ----------
    default : number or tuple of numbers
        The default (tuples are checked element-wise).
    lo, hi : float, optional, keyword-only
        Bounds (None: unbounded on that side). Values must also be finite.
    lo_open, hi_open : bool, keyword-only
        Exclude the bound itself.
    integer : bool, keyword-only
        Values must be integers.
    doc : str, keyword-only
        What the field means (used as the CLI help).
    option : str, optional, keyword-only
        The CLI option that sets it (used in messages); default ``--field-name``.
    unit : str, keyword-only
        Unit, for the help text.
    """
    meta = dict(
        lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, integer=integer, doc=doc, option=option, unit=unit
    )
    if isinstance(default, (list, tuple)):
        return dataclasses.field(default=tuple(default), metadata={"bounds": meta})
    return dataclasses.field(default=default, metadata={"bounds": meta})


def describe_range(meta: dict) -> str:
    """``[1, 16]``-style text of a field's range."""
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") or lo is None else "["
    right = ")" if meta.get("hi_open") or hi is None else "]"
    f = (lambda v: f"{v:g}") if not meta.get("integer") else (lambda v: str(int(v)))
    return f"{left}{f(lo) if lo is not None else '-inf'}, {f(hi) if hi is not None else 'inf'}{right}"


def check_value(value: Any, meta: dict, name: str) -> None:
    """Raise :class:`~spcwarp.core.errors.SpcwarpError` unless ``value`` lies in the range ``meta`` describes."""
    values = value if isinstance(value, (list, tuple)) else (value,)
    kind = "an integer" if meta.get("integer") else "a number"
    rng = describe_range(meta)
    for v in values:
        bad = isinstance(v, bool) or not isinstance(v, (int, float)) and not hasattr(v, "__float__")
        if not bad:
            fv = float(v)
            bad = not math.isfinite(fv)
            if not bad and meta.get("integer"):
                bad = fv != int(fv)
            lo, hi = meta.get("lo"), meta.get("hi")
            if not bad and lo is not None:
                bad = fv <= lo if meta.get("lo_open") else fv < lo
            if not bad and hi is not None:
                bad = fv >= hi if meta.get("hi_open") else fv > hi
        if bad:
            raise SpcwarpError(f"{name}: must be {kind} in {rng}, got {value!r}")


def check_bounds(obj: Any) -> None:
    """Check every :func:`bounded` field of a dataclass instance (call it in ``__post_init__``)."""
    for f in dataclasses.fields(obj):
        meta = f.metadata.get("bounds")
        if meta is None:
            continue
        value = getattr(obj, f.name)
        if value is None:
            continue
        check_value(value, meta, meta.get("option") or "--" + f.name.replace("_", "-"))


def field_info(cls: type, name: str) -> tuple[Any, dict]:
    """``(default, bounds metadata)`` of field ``name`` of dataclass ``cls``."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            default = f.default if f.default is not dataclasses.MISSING else None
            return default, dict(f.metadata.get("bounds") or {})
    raise KeyError(name)


def add_option(
    parser: argparse.ArgumentParser,
    cls: type,
    name: str,
    flag: str | None = None,
    *,
    help: str | None = None,
    default: Any = dataclasses.MISSING,
    **kw: Any,
) -> argparse.Action:
    """Add the CLI option for field ``name`` of settings dataclass ``cls``: default, help and range from it.

    The value is range-checked when parsed, so a bad option is one line naming the flag.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    cls : dataclass type
    name : str
        Field name.
    flag : str, optional
        Option string (default ``--field-name``).
    help, default : optional, keyword-only
        Override the field's doc and default.
    """
    d, meta = field_info(cls, name)
    if default is not dataclasses.MISSING:
        d = default
    flag = flag or "--" + name.replace("_", "-")
    integer = bool(meta.get("integer"))

    def parse(text: str) -> Any:
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if meta:
            try:
                check_value(v, meta, flag)
            except SpcwarpError as exc:
                raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[1]) from None
        return v

    text = help if help is not None else meta.get("doc", "")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if meta:
        text += f"; valid {describe_range(meta)}{unit}"
    if d is not None:
        text += f" (default {d}{unit})"
    return parser.add_argument(flag, type=parse, default=d, help=text, **kw)
