"""Warp runtime set-up shared by every stage: quiet initialisation and device names."""

from __future__ import annotations

import warp as wp

from spcwarp.core.errors import SpcwarpError

_initialised = False


def init() -> None:
    """Initialise Warp once, quietly (no banner, no per-module compile messages).

    Examples
    --------
    >>> import warp as wp
    >>> from spcwarp.core.runtime import init
    >>> init()
    >>> init()  # again: nothing happens
    >>> wp.config.quiet
    True
    """
    global _initialised
    if not _initialised:
        wp.config.quiet = True
        # recent Warp ignores ``quiet``: its banner and module-load messages are INFO-level log records
        if hasattr(wp.config, "log_level"):
            wp.config.log_level = wp.LOG_WARNING
        _init_filtered()
        _initialised = True


_NO_DRIVER = b"Could not find or load the NVIDIA CUDA driver"


def _init_filtered() -> None:
    """``wp.init()`` with the native "no CUDA driver" notice dropped from stderr (a CPU-only machine is
    a supported configuration, and the CLI promises one line per error); any other output is kept."""
    import os
    import sys
    import tempfile

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as cap:
        os.dup2(cap.fileno(), fd)
        try:
            wp.init()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            cap.seek(0)
            text = b"".join(line for line in cap.read().splitlines(True) if _NO_DRIVER not in line)
            if text:
                os.write(fd, text)


def devices() -> list[str]:
    """Names of the devices kernels can run on: always ``"cpu"``, plus ``"cuda:N"`` per visible GPU.

    Returns
    -------
    list of str

    Examples
    --------
    >>> from spcwarp.core.runtime import devices
    >>> devices()[0]
    'cpu'
    """
    init()
    return [str(d) for d in wp.get_devices()]


def resolve_device(name: str | None = None) -> str:
    """Validate a device name (``"cpu"``, ``"cuda"``, ``"cuda:0"`` ...); ``None`` means Warp's default.

    Raises
    ------
    ValueError
        When the device does not exist on this machine; the message lists the ones that do.

    Examples
    --------
    >>> from spcwarp.core.runtime import resolve_device
    >>> resolve_device("cpu")
    'cpu'
    >>> resolve_device("tpu:0")
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: unknown device 'tpu:0'; available: cpu...
    """
    init()
    if name is None:
        return str(wp.get_device())
    try:
        return str(wp.get_device(name))
    except Exception as exc:  # warp raises RuntimeError/ValueError depending on version
        raise SpcwarpError(f"unknown device {name!r}; available: {', '.join(devices())}") from exc


def device_description(name: str) -> str:
    """Human-readable name of a device (GPU model, or the CPU's name), for benchmark records.

    Examples
    --------
    >>> from spcwarp.core.runtime import device_description
    >>> device_description("cpu")  # e.g. 'AMD EPYC 7763 64-Core Processor x2 (cpu)'
    '... (cpu)'
    """
    init()
    dev = wp.get_device(name)
    if dev.is_cuda:
        return f"{dev.name} ({name})"
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import os

    return f"{cpu} x{os.cpu_count()} ({name})"
