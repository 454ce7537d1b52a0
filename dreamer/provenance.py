"""Where and with what code a figure was obtained: the machine, and the git commit of this checkout."""
from __future__ import annotations

import importlib.metadata
import platform
import subprocess
from pathlib import Path

# The distributions whose versions change what a run computes: the products (torch), the physics and
# the frames (mujoco, dm_control, pybullet; Mesa renders them, and its version is the system's), the
# arrays in between (numpy).
RUN_PACKAGES = ("torch", "numpy", "mujoco", "dm_control", "pybullet", "gymnasium")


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


def package_versions(names=RUN_PACKAGES) -> dict[str, str | None]:
    """The installed version of each distribution in ``names`` (None where it is not installed): two
    machines of one CPU kind pretrain different in-domain encoders when these differ."""
    versions = {}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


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
