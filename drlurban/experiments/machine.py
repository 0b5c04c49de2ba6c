"""What a measurement ran on: the CPU, its load, the commit and the library versions.

Timings move with the machine and what else runs on it, so every file of measured times
(`benchmarks/results/`, `notebooks/assignments/timings.md`) carries these beside its figures.
"""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("torch", "numpy", "highway-env", "gymnasium", "opencv-python-headless", "stable-baselines3", "otter-grader")


def cpu_name() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one), the cores this process may
    use, and the widest vector instructions torch uses on it (AVX2, AVX512, ...: whether bf16
    or float64 pays depends on them)."""
    import torch

    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{name}, {cores} cores, torch {torch.backends.cpu.get_cpu_capability()}"


def load() -> float:
    """The 1-minute load average: how many processes wanted a core, on average."""
    return os.getloadavg()[0]


def commit() -> str:
    """The repository's commit, marked when the tracked files differ from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return f"{head} with uncommitted changes" if dirty else head


def versions() -> str:
    """Python's version and those of the installed libraries among PACKAGES."""
    found = [f"python {platform.python_version()}"]
    for package in PACKAGES:
        try:
            found.append(f"{package} {metadata.version(package)}")
        except metadata.PackageNotFoundError:
            pass
    return ", ".join(found)
