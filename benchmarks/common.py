"""What every benchmark script shares: a description of the machine, and writing its report."""
from __future__ import annotations

import platform
from pathlib import Path


def machine(*extra: str) -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return ", ".join([cpu, f"Python {platform.python_version()}", *extra])


def write_report(text: str, path: Path) -> None:
    """Print the report and save it (with its date, machine and command inside) under results/."""
    print(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
