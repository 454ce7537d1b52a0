"""Where and with what code a figure was obtained: the machine, and the git commit of this checkout."""
from __future__ import annotations

import platform
import subprocess
from pathlib import Path


def machine(*extra: str) -> str:
    """CPU model and Python version (and any ``extra``), for dating and placing a measurement."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return ", ".join([cpu, f"Python {platform.python_version()}", *extra])


def code_version() -> str | None:
    """The commit this package runs from, with ``+modified`` when tracked files differ from it;
    None outside a git checkout (an installed wheel) or without git."""
    here = Path(__file__).resolve().parent
    try:
        def git(*args: str) -> subprocess.CompletedProcess:
            return subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True, timeout=10)

        head = git("rev-parse", "--short=12", "HEAD")
        if head.returncode != 0:
            return None
        modified = git("diff", "--quiet", "HEAD", "--", ".").returncode != 0
        return head.stdout.strip() + ("+modified" if modified else "")
    except (OSError, subprocess.SubprocessError):
        return None
