"""The machine a benchmark ran on, for RESULTS.md (benchmarks import it as a sibling module)."""

from __future__ import annotations

import os
import platform


def describe_machine(*extras: str) -> str:
    """Cores, CPU model and Python version, then any ``extras`` (e.g. library versions)."""
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return ", ".join((f"{os.cpu_count()} cores", cpu, f"Python {platform.python_version()}",
                      *extras))
