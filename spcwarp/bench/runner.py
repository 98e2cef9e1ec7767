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
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass

import warp as wp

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

CASE_MODULES = ["shape", "render", "lmap", "gravity", "harmonics"]
"""Modules of :mod:`spcwarp.bench`, one per stage."""


@dataclass(frozen=True)
class Timing:
    """Result of :func:`time_call`.

    seconds : float, median wall time of one call (device synchronised)
    best : float, fastest call, seconds
    repeats : int, timed calls
    """

    seconds: float
    best: float
    repeats: int


def time_call(
    fn: Callable[[], object], device: str, *, repeats: int = 5, warmup: int = 1, max_seconds: float = 20.0
) -> Timing:
    """Median wall time of ``fn()`` on ``device``, synchronising before and after every call.

    Warm-up calls (kernel compilation, allocation) are not timed; stops early after ``max_seconds``.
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
    """
    init()
    records: list[dict] = []
    mods = []
    for mod_name in only or CASE_MODULES:
        try:
            mods.append((mod_name, importlib.import_module(f"spcwarp.bench.{mod_name}")))
        except ModuleNotFoundError as exc:
            raise SpcwarpError(f"unknown benchmark {mod_name!r}; known: {', '.join(CASE_MODULES)}") from exc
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
    """JSON text of a :func:`run_benchmarks` result."""
    return json.dumps(result, indent=2)


def to_markdown(result: dict) -> str:
    """A Markdown table of a :func:`run_benchmarks` result (one row per record)."""
    rows = [
        "| case | device | sizes | time (s) | throughput | vs baseline | vs limit |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["records"]:
        sizes = ", ".join(f"{k}={v}" for k, v in r["sizes"].items())
        base = f"{r['ratio_to_baseline']:.3g}x {r['baseline']}" if "ratio_to_baseline" in r else ""
        lim = f"{r['ratio_to_limit']:.1%} of {r['limit']}" if "ratio_to_limit" in r else ""
        rows.append(
            f"| {r['name']} | {r['device_name']} | {sizes} | {r['time_s']:.4g} | "
            f"{r['throughput']:.3g} {r['throughput_unit']} | {base} | {lim} |"
        )
    return "\n".join(rows)
