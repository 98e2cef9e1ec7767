"""Warp runtime set-up shared by every stage: quiet initialisation and device names."""

from __future__ import annotations

import warp as wp

_initialised = False


def init() -> None:
    """Initialise Warp once, quietly (no banner, no per-module compile messages)."""
    global _initialised
    if not _initialised:
        wp.config.quiet = True
        # recent Warp ignores ``quiet``: its banner and module-load messages are INFO-level log records
        if hasattr(wp.config, "log_level"):
            wp.config.log_level = wp.LOG_WARNING
        wp.init()
        _initialised = True


def devices() -> list[str]:
    """Names of the devices kernels can run on: always ``"cpu"``, plus ``"cuda:N"`` per visible GPU.

    Returns
    -------
    list of str
    """
    init()
    return [str(d) for d in wp.get_devices()]


def resolve_device(name: str | None = None) -> str:
    """Validate a device name (``"cpu"``, ``"cuda"``, ``"cuda:0"`` ...); ``None`` means Warp's default.

    Raises
    ------
    ValueError
        When the device does not exist on this machine; the message lists the ones that do.
    """
    init()
    if name is None:
        return str(wp.get_device())
    try:
        return str(wp.get_device(name))
    except Exception as exc:  # warp raises RuntimeError/ValueError depending on version
        raise ValueError(f"unknown device {name!r}; available: {', '.join(devices())}") from exc


def device_description(name: str) -> str:
    """Human-readable name of a device (GPU model, or the CPU's name), for benchmark records."""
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
