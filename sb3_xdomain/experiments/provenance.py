"""What a result file records about where it came from: package versions and the git revision."""

from __future__ import annotations

import pathlib
import platform
from importlib import metadata
from typing import Any

#: The packages whose versions the reproduction records.
PACKAGES = ("sb3-xdomain", "stable-baselines3", "gymnasium", "numpy", "scipy", "scikit-learn", "torch", "optuna",
            "matplotlib")


def package_versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """The installed version of each of ``packages``, and Python's (what a result file records)."""
    versions = {}
    for name in packages:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    versions["python"] = platform.python_version()
    return versions


def git_revision() -> dict[str, Any]:
    """The package's git commit and whether its tracked files differ from it (``{}`` outside a git checkout)."""
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10,
                                check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {}
    return {"commit": commit, "modified_files": status.splitlines()}
