"""What a run scored under: the libraries' versions and the CPU.

A report's rows reproduce to the last bit only under the same numerical libraries (and,
for some reductions, the same CPU features): an ulp of difference redraws the `chance`
coin and can tip a near-tied mixture fit. run.json records this beside the code versions,
so a row that differs elsewhere can be traced to its cause (constraints.txt pins the
versions `make setup` installs).
"""
from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path

LIBRARIES = ("numpy", "scipy", "scikit-learn", "pandas", "pyarrow", "opencv-python-headless", "pybullet")


def cpu_model() -> str:
    """/proc/cpuinfo's model name (the platform's processor string elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment() -> dict[str, object]:
    """Python, the numerical libraries' versions (None when not installed) and the CPU."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"python": platform.python_version(), "machine": platform.machine(), "cpu": cpu_model(),
            "libraries": versions}
