"""Benchmark runner behind ``spcwarp bench``: times benchmark cases and writes JSON records.

A case module in :mod:`spcwarp.bench` exposes ``run(device: str, *, quick: bool) -> list[dict]``
and builds its records with :func:`record`, timing with :func:`time_call`. Every record names the
device, the sizes, the time, the throughput and its ratio to a baseline measured in the same run
(and, where known, to the hardware limit).
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass

import warp as wp

from spcwarp.core import jsonsafe
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import device_description, init

NOMINAL_BANDWIDTH = [
    ("H200", 4.8e12, "H200 nominal HBM3e bandwidth 4.8 TB/s"),
    ("H100 PCIe", 2.0e12, "H100 PCIe nominal HBM2e bandwidth 2.0 TB/s"),
    ("H100", 3.35e12, "H100 SXM nominal HBM3 bandwidth 3.35 TB/s"),
    ("A100", 2.0e12, "A100 nominal HBM2e bandwidth 2.0 TB/s"),
]
"""(name fragment, bytes/s, label): nominal memory bandwidth of known cards, first match wins."""

_MEMORY_LIMITS: dict[str, tuple[str, float]] = {}

CASE_MODULES = ["shape", "render", "lmap", "geometry", "gravity", "harmonics", "dataset", "gtm", "scale"]
"""Modules of :mod:`spcwarp.bench`, one per stage."""


@dataclass(frozen=True)
class Timing:
    """Result of :func:`time_call`.

    seconds : float, median wall time of one call (device synchronised)
    best : float, fastest call, seconds
    repeats : int, timed calls

    Examples
    --------
    >>> from spcwarp.bench.runner import Timing
    >>> Timing(seconds=0.5, best=0.4, repeats=3)
    Timing(seconds=0.5, best=0.4, repeats=3)
    """

    seconds: float
    best: float
    repeats: int


def time_call(
    fn: Callable[[], object], device: str, *, repeats: int = 5, warmup: int = 1, max_seconds: float = 20.0
) -> Timing:
    """Median wall time of ``fn()`` on ``device``, synchronising before and after every call.

    Warm-up calls (kernel compilation, allocation) are not timed; stops early after ``max_seconds``.

    Examples
    --------
    >>> from spcwarp.bench.runner import time_call
    >>> t = time_call(lambda: sum(range(1000)), "cpu", repeats=3)
    >>> t.repeats, 0.0 < t.best <= t.seconds
    (3, True)
    """
    init()
    for _ in range(warmup):
        fn()
    wp.synchronize_device(device)
    times: list[float] = []
    start = time.perf_counter()
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - start > max_seconds:
            break
    times.sort()
    return Timing(times[len(times) // 2], times[0], len(times))


def memory_limit(device: str) -> tuple[str, float]:
    """The memory-bandwidth limit of a device, measured once per run: ``(label, bytes/s)``.

    CPU: a numpy streaming copy of a 256 MiB float64 array. CUDA: a device-to-device ``wp.copy`` of
    1 GiB (bytes read + written / time), the practical ceiling; the card's nominal figure from
    :data:`NOMINAL_BANDWIDTH` is named in the label where the card is known.

    Examples
    --------
    Copies 256 MiB five times, so not run here:

    >>> from spcwarp.bench.runner import memory_limit
    >>> label, bandwidth = memory_limit("cpu")  # doctest: +SKIP
    >>> label  # doctest: +SKIP
    'numpy streaming copy (measured, same run)'
    """
    if device in _MEMORY_LIMITS:
        return _MEMORY_LIMITS[device]
    init()
    dev = wp.get_device(device)
    best = float("inf")
    if dev.is_cuda:
        n = 256 * 1024 * 1024
        a = wp.ones(n, dtype=wp.float32, device=device)
        b = wp.empty(n, dtype=wp.float32, device=device)
        wp.copy(b, a)
        for _ in range(5):
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            wp.copy(b, a)
            wp.synchronize_device(device)
            best = min(best, time.perf_counter() - t0)
        nominal = next((lab for frag, _, lab in NOMINAL_BANDWIDTH if frag.lower() in dev.name.lower()), None)
        label = "device-to-device copy (measured, same run)" + (f"; {nominal}" if nominal else "")
        result = (label, 2.0 * 4 * n / best)
        del a, b
    else:
        import numpy as np

        a = np.ones(32 * 1024 * 1024)
        c = np.empty_like(a)
        for _ in range(5):
            t0 = time.perf_counter()
            np.copyto(c, a)
            best = min(best, time.perf_counter() - t0)
        result = ("numpy streaming copy (measured, same run)", 2.0 * a.nbytes / best)
    _MEMORY_LIMITS[device] = result
    return result


def record(
    name: str,
    device: str,
    *,
    sizes: dict,
    timing: Timing,
    work: float,
    unit: str,
    baseline: str | None = None,
    baseline_throughput: float | None = None,
    limit: str | None = None,
    limit_throughput: float | None = None,
    extra: dict | None = None,
) -> dict:
    """One benchmark record.

    Parameters
    ----------
    name : str, the case (e.g. ``"shape.properties"``)
    device : str, Warp device name
    sizes : dict, the problem sizes (e.g. ``{"q": 512}``)
    timing : Timing
    work : float, units of work done by one call (pairs, rays, bytes ...)
    unit : str, the name of that unit per second (``"rays/s"``)
    baseline, baseline_throughput : name and throughput (same unit) of a baseline measured in the same run
    limit, limit_throughput : name and throughput of the hardware limit (e.g. memory bandwidth)

    Examples
    --------
    >>> from spcwarp.bench.runner import Timing, record
    >>> r = record("demo.sum", "cpu", sizes={"n": 1000}, timing=Timing(0.5, 0.4, 3), work=1000.0,
    ...            unit="items/s", baseline="numpy", baseline_throughput=500.0)
    >>> r["throughput"], r["ratio_to_baseline"], r["device_name"]
    (2000.0, 4.0, '... (cpu)')
    """
    thr = work / timing.seconds if timing.seconds > 0 else float("inf")
    rec = {
        "name": name,
        "device": device,
        "device_name": device_description(device),
        "sizes": sizes,
        "time_s": timing.seconds,
        "best_time_s": timing.best,
        "repeats": timing.repeats,
        "throughput": thr,
        "throughput_unit": unit,
    }
    if baseline is not None and baseline_throughput:
        rec["baseline"] = baseline
        rec["baseline_throughput"] = baseline_throughput
        rec["ratio_to_baseline"] = thr / baseline_throughput
    if limit is not None and limit_throughput:
        rec["limit"] = limit
        rec["limit_throughput"] = limit_throughput
        rec["ratio_to_limit"] = thr / limit_throughput
    if extra:
        rec.update(extra)
    return rec


def run_benchmarks(
    devices: list[str],
    *,
    only: list[str] | None = None,
    quick: bool = False,
    progress: bool = True,
    sizes: dict[str, str] | None = None,
) -> dict:
    """Run the benchmark cases of every module in ``only`` (default all) on each device.

    Parameters
    ----------
    devices : Warp device names
    only : case modules (default :data:`CASE_MODULES`)
    quick : bool, reduced sizes
    progress : bool, a line per module and device
    sizes : dict, optional, size overrides (``KEY -> VALUE`` strings) handed to the modules whose
        ``run`` takes ``sizes`` (e.g. :data:`spcwarp.bench.lmap.SIZES`); an error when none does

    Returns
    -------
    dict with ``host``, ``warp_version``, ``sizes`` and ``records`` (list of :func:`record` dicts)

    Examples
    --------
    Even the quick cases take minutes, so not run here:

    >>> from spcwarp.bench.runner import run_benchmarks, to_markdown
    >>> result = run_benchmarks(["cpu"], only=["shape"], quick=True, progress=False)  # doctest: +SKIP
    >>> print(to_markdown(result))  # doctest: +SKIP
    | case | device | sizes | time (s) | throughput | vs baseline | vs limit |
    ...
    >>> run_benchmarks(["cpu"], only=["physics"])
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: unknown benchmark 'physics'; known: shape, render, lmap, geometry, gravity, harmonics, dataset, gtm, scale
    """
    init()
    records: list[dict] = []
    names = list(only or CASE_MODULES)
    unknown = [n for n in names if n not in CASE_MODULES]
    if unknown:  # before any case runs
        raise SpcwarpError(f"unknown benchmark {unknown[0]!r}; known: {', '.join(CASE_MODULES)}")
    mods = []
    for mod_name in names:
        try:
            mods.append((mod_name, importlib.import_module(f"spcwarp.bench.{mod_name}")))
        except ModuleNotFoundError as exc:
            if exc.name != f"spcwarp.bench.{mod_name}":
                raise
            raise SpcwarpError(f"benchmark {mod_name!r} is not installed") from exc
    takes = {name: "sizes" in inspect.signature(mod.run).parameters for name, mod in mods}
    if sizes and not any(takes.values()):
        raise SpcwarpError(f"--size: none of {', '.join(n for n, _ in mods)} takes sizes")
    for mod_name, mod in mods:
        for dev in devices:
            if progress:
                print(f"bench {mod_name} on {dev} ...", flush=True)
            kw = {"sizes": sizes} if sizes and takes[mod_name] else {}
            records.extend(mod.run(dev, quick=quick, **kw))
    return {
        "host": platform.node(),
        "python": platform.python_version(),
        "warp_version": wp.config.version,
        "quick": quick,
        "sizes": dict(sizes or {}),
        "records": records,
    }


def to_json(result: dict) -> str:
    """JSON text of a :func:`run_benchmarks` result: strict JSON (a non-finite throughput is ``null``
    and listed under ``"nonfinite"``, see :func:`spcwarp.core.jsonsafe.dumps`).

    Examples
    --------
    >>> import json
    >>> from spcwarp.bench.runner import to_json
    >>> json.loads(to_json({"records": [{"name": "a", "throughput": float("inf")}]}))
    {'records': [{'name': 'a', 'throughput': None}], 'nonfinite': ['records[0].throughput']}
    """
    return jsonsafe.dumps(result, indent=2)


_RECORD_FIELDS = {
    "name": str,
    "device_name": str,
    "sizes": dict,
    "time_s": (int, float, type(None)),
    "throughput": (int, float, type(None)),
    "throughput_unit": str,
}
"""Fields :func:`to_markdown` needs in every record, with their JSON types (null for a non-finite number)."""


def load_result(path: str) -> dict:
    """Read a benchmark JSON file written by ``spcwarp bench --out``, checking what :func:`to_markdown` needs.

    Raises
    ------
    InputFileError
        Naming the file (and the record and field) when it is not text, not JSON, or not a result.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.bench.runner import Timing, load_result, record, to_json
    >>> r = record("demo.sum", "cpu", sizes={"n": 1000}, timing=Timing(0.5, 0.4, 3), work=1000.0, unit="items/s")
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "bench.json"
    >>> _ = path.write_text(to_json({"records": [r]}))
    >>> load_result(str(path))["records"][0]["name"]
    'demo.sum'
    >>> _ = path.write_text('{"records": [{"name": "demo.sum"}]}')
    >>> load_result(str(path))
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.InputFileError: ...bench.json: records[0] has no field 'device_name'
    """
    from pathlib import Path

    from spcwarp.core.errors import InputFileError

    if not str(path).strip():
        raise SpcwarpError("--markdown: empty file name")
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise InputFileError(path, "not a benchmark JSON file (not UTF-8 text)") from None
    try:
        result = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(
            path, f"not a benchmark JSON file ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    if not isinstance(result, dict) or "records" not in result:
        raise InputFileError(path, "not a benchmark JSON file (no 'records')")
    records = result["records"]
    if not isinstance(records, list):
        raise InputFileError(path, "not a benchmark JSON file ('records' is not a list)")
    for i, r in enumerate(records):
        if not isinstance(r, dict):
            raise InputFileError(path, f"records[{i}] is not an object")
        for key, kind in _RECORD_FIELDS.items():
            if key not in r:
                raise InputFileError(path, f"records[{i}] has no field {key!r}")
            if not isinstance(r[key], kind) or isinstance(r[key], bool):
                raise InputFileError(path, f"records[{i}].{key} has the wrong type ({type(r[key]).__name__})")
    return result


def _num(value: object, fmt: str) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return format(value, fmt)
    return "n/a"


def to_markdown(result: dict) -> str:
    """A Markdown table of a :func:`run_benchmarks` result (one row per record); ``n/a`` for a missing
    or non-finite number.

    Examples
    --------
    >>> from spcwarp.bench.runner import Timing, record, to_markdown
    >>> r = record("demo.sum", "cpu", sizes={"n": 1000}, timing=Timing(0.5, 0.4, 3), work=1000.0,
    ...            unit="items/s", baseline="numpy", baseline_throughput=500.0)
    >>> print(to_markdown({"records": [r]}))
    | case | device | sizes | time (s) | throughput | vs baseline | vs limit |
    | --- | --- | --- | --- | --- | --- | --- |
    | demo.sum | ... (cpu) | n=1000 | 0.5 | 2e+03 items/s | 4x numpy |  |
    """
    rows = [
        "| case | device | sizes | time (s) | throughput | vs baseline | vs limit |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["records"]:
        sizes = ", ".join(f"{k}={v}" for k, v in r["sizes"].items())
        base = (
            f"{_num(r['ratio_to_baseline'], '.3g')}x {r.get('baseline', '')}"
            if "ratio_to_baseline" in r
            else ""
        )
        lim = f"{_num(r['ratio_to_limit'], '.1%')} of {r.get('limit', '')}" if "ratio_to_limit" in r else ""
        rows.append(
            f"| {r['name']} | {r['device_name']} | {sizes} | {_num(r['time_s'], '.4g')} | "
            f"{_num(r['throughput'], '.3g')} {r['throughput_unit']} | {base} | {lim} |"
        )
    return "\n".join(rows)
