"""magbench's version: one source, the package metadata (pyproject.toml's `version`)."""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path


@functools.cache  # fixed for the process; a lab's refit asks it once per session
def software_version() -> str:
    """magbench's version as installed (recorded with every session, fit and certificate)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("magbench")
    except PackageNotFoundError:  # run from a source tree: the version it declares
        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        try:
            declared = str(tomllib.loads(pyproject.read_text("utf-8"))["project"]["version"])
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            declared = "unknown"
        return f"{declared} (not installed)"
