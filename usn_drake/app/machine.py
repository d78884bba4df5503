"""What machine a result came from: every benchmark and run records it."""

from __future__ import annotations

import platform


def machine_info() -> dict:
    import os

    info = {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            # Shared machines: a load above the core count slows every timing in the same result.
            "load_average_1m": round(os.getloadavg()[0], 2)}
    from importlib import metadata

    for package in ("drake", "torch", "numpy"):
        try:
            info[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            pass
    return info
