"""What machine a result came from: every benchmark and run records it."""

from __future__ import annotations

import platform


def machine_info() -> dict:
    import os

    info = {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()}
    try:
        import pydrake

        info["drake"] = getattr(pydrake, "__version__", "unknown")
    except ImportError:
        pass
    return info
